"""The paper preset's numbers did not move with issue 11 (the engine family, the new kernel).

The reference values below are the output of the implementation before issue 11 (commit 171a2ee,
``evaluate(designs, backend="numba")``), computed once and pasted here: paper-run-1 and four
designs drawn by ``PAPER_SPACE.sample(np.random.default_rng(11), 4)``. At the defaults of every
new EngineSpec field the model is the old one, so they must hold to round-off. They were computed
on another machine, so "round-off" is :data:`tolerances.RECORDED_RTOL` (1e-9 relative, a
thousandfold above the ~1e-13 another CPU's rounding can make here), not bit-identity; on the
development machine they agree to 1e-15. The designs themselves are exact: uniform draws from
PCG64 mapped by +, * and / (no stiffness variable, so no exp), which IEEE arithmetic rounds the
same on every machine.
"""

import numpy as np
from tolerances import RECORDED_RTOL

from mount_env import PAPER_DESIGNS, PAPER_ENGINE, PAPER_SPACE, evaluate, peak_displacement

REF_DESIGNS = np.array(
    [
        [
            0.42,
            0.15,
            0.14,
            0.42,
            0.13,
            0.14,
            0.26,
            0.05,
            -0.05,
            3.0,
            2.0,
            1.0,
            3.0,
            2.0,
            1.0,
            1.0,
            6.0,
            1.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
        [
            0.2385710608307599,
            0.099855572488023,
            0.14059934304934296,
            0.20860670251158336,
            0.029585216915491187,
            0.27128440918414776,
            0.22112617284625907,
            0.025954789879859597,
            0.27933138131671,
            2.437671855927657,
            -2.6201375254041803,
            0.22780043606525346,
            3.2568590503359847,
            -4.493823684777414,
            -7.240638542660893,
            5.760791890079837,
            3.4072116820496756,
            0.24764626966320868,
            114.0251169490769,
            17.66709679320948,
            173.12891014702996,
            -106.37659392118383,
        ],
        [
            0.36611910885956833,
            0.09672493938467755,
            0.04130994202417923,
            0.37747859118471305,
            0.04706024633351611,
            0.22088107351139338,
            0.4602000655527244,
            0.025751934245570207,
            0.08682928269530844,
            -4.457102149325912,
            -8.337660045295152,
            7.9188861650073505,
            -1.4010261590432922,
            -7.046174000758118,
            3.467247145518215,
            -5.955679444239237,
            8.028621573763537,
            -5.657034851629437,
            -168.0931125441257,
            -107.72317650196106,
            -55.53076544796977,
            -11.19306116790554,
        ],
        [
            0.4718403016686682,
            0.13947221774725957,
            0.03572826429697809,
            0.20506316452924936,
            0.0319647388209962,
            0.2985743502158682,
            0.3379147939679554,
            0.13820798326375186,
            -0.0781327754392648,
            -9.318994421059248,
            6.91780212890115,
            1.7576388133372092,
            -3.8258051359087593,
            -3.652467234373251,
            -8.215254911645026,
            -6.546607977828491,
            -9.508277850696274,
            6.782496967455633,
            -12.130849006860558,
            -134.20695021892908,
            86.12887465212913,
            -109.56498121968446,
        ],
        [
            0.2185760705445358,
            0.11967842146480763,
            0.25830310069651263,
            0.20808302341541085,
            0.16102719797833387,
            -0.023931993308663704,
            0.22787042649096415,
            0.0035924071305112326,
            0.01719002680483439,
            4.542234879638363,
            -0.136420979837661,
            7.058399889090555,
            -5.655773929570193,
            -3.696345057131367,
            -4.8371829629082335,
            9.56602274628434,
            8.820119893028696,
            -3.1862764828698182,
            -23.039458706760826,
            -66.84493366661297,
            88.7432102299478,
            -165.59528308085152,
        ],
    ]
)
REF_MOUNT_PEAKS_M = np.array(
    [
        [9.373816439871151e-05, 9.322569170917837e-05, 9.110531896798045e-05],
        [0.0004580659150471781, 0.0005790326829891159, 0.0005921796415878282],
        [0.0005807580776082195, 0.0005926713531424645, 0.0006312971552943188],
        [0.0008487691450746863, 0.000733097804293367, 0.0007256672338175483],
        [0.0006245713714302486, 0.00039568378145479185, 0.00038280479046365253],
    ]
)
REF_FREQUENCIES_HZ = np.array(
    [
        [
            0.08121307912109,
            0.8649366832237585,
            1.9259279233070374,
            3.3292315176187026,
            6.374775108322491,
            11.181772625005856,
        ],
        [
            0.0733693149639976,
            0.6241030432913013,
            1.4656440581654258,
            3.3059024247180404,
            5.490255921597015,
            9.28763354652479,
        ],
        [
            0.46080152565184496,
            0.5732443941785083,
            1.8642883795143332,
            3.279036765329101,
            6.5913964338181215,
            11.887471375401427,
        ],
        [
            0.8279845331041352,
            1.4011825700974727,
            3.2788471202617715,
            3.8741784647495097,
            6.438139764588806,
            10.657636959041414,
        ],
        [
            0.7267950030060201,
            1.1487334403620437,
            2.7351132576642434,
            3.429429234500854,
            4.959955708748578,
            7.912789946322403,
        ],
    ]
)


def test_the_reference_designs_are_the_ones_drawn_then():
    drawn = PAPER_SPACE.sample(np.random.default_rng(11), 4)
    np.testing.assert_array_equal(REF_DESIGNS[0], PAPER_DESIGNS["paper-run-1"])
    np.testing.assert_array_equal(REF_DESIGNS[1:], drawn)


def test_peaks_and_frequencies_equal_the_pre_change_implementation_to_round_off():
    result = evaluate(REF_DESIGNS, PAPER_ENGINE)
    np.testing.assert_allclose(result.mount_peaks_m, REF_MOUNT_PEAKS_M, rtol=RECORDED_RTOL, atol=0)
    np.testing.assert_allclose(
        result.peak_m, REF_MOUNT_PEAKS_M.max(axis=1), rtol=RECORDED_RTOL, atol=0
    )
    # The smallest frequencies are differences of large eigenvalues: compare them on the scale
    # of the largest (eigenvalue rounding), the others relatively.
    scale = REF_FREQUENCIES_HZ.max(axis=1, keepdims=True)
    error = np.abs(result.natural_frequencies_hz - REF_FREQUENCIES_HZ)
    assert np.all(error <= RECORDED_RTOL * (np.abs(REF_FREQUENCIES_HZ) + scale)), error / scale
    for backend in ("numba", "numpy"):
        np.testing.assert_allclose(
            peak_displacement(REF_DESIGNS, backend=backend),
            REF_MOUNT_PEAKS_M.max(axis=1),
            rtol=RECORDED_RTOL,
            atol=0,
        )


def test_the_default_space_and_engine_are_the_paper_s():
    from mount_env.design import DesignSpace

    assert DesignSpace.paper() == PAPER_SPACE
    explicit = evaluate(REF_DESIGNS, PAPER_ENGINE, space=DesignSpace.paper(4, 3))
    np.testing.assert_array_equal(explicit.mount_peaks_m, evaluate(REF_DESIGNS).mount_peaks_m)

import numpy as np
import pytest
from hypothesis import given
from strategies import normalized_designs

from mount_env import PAPER_DESIGNS, PAPER_SPACE, DesignSpace, peak_displacement


def test_paper_space_layout():
    assert PAPER_SPACE.dim == 22
    assert PAPER_SPACE.names[:3] == ("x1", "y1", "z1")
    assert PAPER_SPACE.names[9] == "theta_x1" and PAPER_SPACE.names[-1] == "alpha4"
    assert PAPER_SPACE.units.count("m") == 9 and PAPER_SPACE.units.count("deg") == 13
    assert PAPER_SPACE.lower[:3] == (0.20, 0.00, -0.10)
    assert PAPER_SPACE.upper[:3] == (0.50, 0.20, 0.30)
    assert PAPER_SPACE.lower[9:18] == (-10.0,) * 9 and PAPER_SPACE.upper[18:] == (180.0,) * 4


def test_paper_designs_are_table_4_in_metres_inside_the_bounds():
    assert list(PAPER_DESIGNS) == [f"paper-run-{i}" for i in range(1, 6)]
    run1 = PAPER_DESIGNS["paper-run-1"]
    assert run1.shape == (22,)
    assert np.allclose(run1[:9], [0.42, 0.15, 0.14, 0.42, 0.13, 0.14, 0.26, 0.05, -0.05])
    assert np.allclose(run1[9:18], [3, 2, 1, 3, 2, 1, 1, 6, 1])
    assert np.all(run1[18:] == 0.0)
    assert PAPER_DESIGNS["paper-run-4"][5] == pytest.approx(0.28)
    for design in PAPER_DESIGNS.values():
        assert PAPER_SPACE.contains(design)
        assert not design.flags.writeable


def test_corners_of_the_box_map_to_the_bounds():
    assert np.allclose(PAPER_SPACE.to_physical(-np.ones(22)), PAPER_SPACE.lower)
    assert np.allclose(PAPER_SPACE.to_physical(np.ones(22)), PAPER_SPACE.upper)
    centre = PAPER_SPACE.to_physical(np.zeros(22))
    assert np.allclose(centre, (PAPER_SPACE.lower_array + PAPER_SPACE.upper_array) / 2)


@given(normalized_designs(5))
def test_to_physical_and_to_normalized_are_inverse(a):
    v = PAPER_SPACE.to_physical(a)
    assert v.shape == (5, 22)
    assert np.all(PAPER_SPACE.contains(v))
    assert np.allclose(PAPER_SPACE.to_normalized(v), a, atol=1e-12)
    assert np.allclose(PAPER_SPACE.to_physical(a[0]), v[0])


def test_bad_shapes_and_values_are_rejected():
    with pytest.raises(ValueError, match=r"shape \(22,\) or \(B, 22\), got shape \(21,\)"):
        PAPER_SPACE.to_physical(np.zeros(21))
    with pytest.raises(ValueError, match="must be finite; entry"):
        PAPER_SPACE.to_normalized(np.full(22, np.nan))
    with pytest.raises(ValueError, match="lower < upper"):
        DesignSpace(PAPER_SPACE.names, PAPER_SPACE.units, PAPER_SPACE.upper, PAPER_SPACE.lower)
    with pytest.raises(ValueError, match="length"):
        DesignSpace(PAPER_SPACE.names[:-1], PAPER_SPACE.units, PAPER_SPACE.lower, PAPER_SPACE.upper)


def test_sampling_is_seeded_and_in_bounds():
    a = PAPER_SPACE.sample(7, 50)
    assert np.array_equal(a, PAPER_SPACE.sample(np.random.default_rng(7), 50))
    assert np.all(PAPER_SPACE.contains(a))
    assert not np.array_equal(a, PAPER_SPACE.sample(8, 50))


def test_designs_outside_the_bounds_are_still_evaluated():
    outside = PAPER_SPACE.to_physical(np.full(22, 1.5))
    assert not PAPER_SPACE.contains(outside)
    assert np.isfinite(peak_displacement(outside))

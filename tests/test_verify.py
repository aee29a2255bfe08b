"""compare.py --verify (issue 19, item 4): a rerun is checked against a committed comparison,
exactly where the versions and platform match and within stated tolerances elsewhere."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import mannwhitneyu

from mount_env.benchmark import comparison, provenance
from mount_env.benchmark import verify as v
from mount_env.benchmark.stats import SummaryRow, summarize
from mount_env.benchmark.suite_stats import nemenyi_critical_difference

ROOT = Path(__file__).resolve().parents[1]


def _row(median, q25, q75, *, runs=5, feasible=1.0, values=(), **extra):
    return {
        "runs": runs,
        "median_value": median,
        "q25_value": q25,
        "q75_value": q75,
        "feasible_rate": feasible,
        "run_values": tuple(values),
        "dim": 22,
        "budget": 440,
        "target_value": 91.2,
        "best_known_value": 90.3,
        "random_median": 720.0,
        **extra,
    }


def _suite(medians: dict[str, dict[str, float]]) -> dict:
    """{problem: {optimiser: median}} → a table, each IQR ± 1 around its median."""
    return {
        (p, o): _row(m, m - 1.0, m + 1.0)
        for p, by_opt in medians.items()
        for o, m in by_opt.items()
    }


def _failed(checks):
    return [c for c in checks if not c.ok]


# --- the pure checks on hand-made tables ---------------------------------------------------


def test_a_rerun_inside_every_tolerance_agrees():
    committed = _suite({"a": {"x": 10.0, "y": 20.0}, "b": {"x": 5.0, "y": 7.0}})
    rerun = _suite({"a": {"x": 10.5, "y": 19.2}, "b": {"x": 5.3, "y": 7.0}})
    checks = v.check_tolerance(committed, rerun, critical_difference=1.0)
    assert checks and not _failed(checks)
    assert any(c.table == "ranking" for c in checks)


def test_a_median_moved_outside_the_widened_iqr_differs_and_one_just_inside_agrees():
    fence = v.Tolerances().iqr_fence
    committed = {("a", "x"): _row(10.0, 9.0, 11.0)}  # IQR 2
    high = 11.0 + fence * 2.0
    inside = v.check_tolerance(committed, {("a", "x"): _row(high, high, high)})
    assert not _failed(inside)
    outside = v.check_tolerance(committed, {("a", "x"): _row(high + 0.01, high, high)})
    [bad] = _failed(outside)
    assert bad.table == "a" and "median" in bad.check and "x" in bad.check


def test_with_the_runs_values_a_complete_separation_differs_and_an_overlap_agrees():
    runs = (1.0, 2.0, 3.0, 4.0, 5.0)
    committed = {("a", "x"): _row(3.0, 2.0, 4.0, values=runs)}
    shifted = tuple(r + 10.0 for r in runs)
    [bad] = _failed(v.check_tolerance(committed, {("a", "x"): _row(13.0, 12, 14, values=shifted)}))
    assert "rank-sum" in bad.check
    overlap = (2.5, 3.5, 4.5, 5.5, 6.5)
    assert not _failed(
        v.check_tolerance(committed, {("a", "x"): _row(4.5, 3.5, 5.5, values=overlap)})
    )


def test_a_mean_rank_change_beyond_the_critical_difference_differs():
    names = ["o1", "o2", "o3", "o4"]
    problems = ["p1", "p2", "p3"]
    committed = _suite({p: {o: float(i) for i, o in enumerate(names)} for p in problems})
    flipped = _suite({p: {o: float(-i) for i, o in enumerate(names)} for p in problems})
    cd = nemenyi_critical_difference(len(names), len(problems))
    assert 3.0 > cd  # the best and the worst swap: their mean ranks move by 3
    bad = [c for c in _failed(v.check_tolerance(committed, flipped, critical_difference=cd))]
    ranking = [c for c in bad if c.table == "ranking"]
    assert {c.check.split(":")[0] for c in ranking} == {"o1", "o4"}
    # the same move is within a CD larger than it
    loose = v.check_tolerance(
        committed, flipped, v.Tolerances(iqr_fence=1e9), critical_difference=3.5
    )
    assert not _failed(loose)


def test_exact_mode_catches_a_one_ulp_change_and_agrees_on_equal_tables():
    committed = _suite({"a": {"x": 91.87418090053860, "y": 95.9}})
    same = json.loads(json.dumps({"|".join(k): r for k, r in committed.items()}))
    same = {
        tuple(k.split("|")): {**r, "run_values": tuple(r["run_values"])} for k, r in same.items()
    }
    assert not _failed(v.check_exact(committed, same))
    moved = {k: dict(r) for k, r in committed.items()}
    moved[("a", "x")]["median_value"] = float(np.nextafter(91.87418090053860, np.inf))
    [bad] = _failed(v.check_exact(committed, moved))
    assert bad.check == "x: median_value" and bad.committed != bad.rerun
    # and the tolerance checks would have let it pass
    assert not _failed(v.check_tolerance(committed, moved))


def test_a_feasible_share_that_flips_differs_and_one_run_more_agrees():
    committed = {("a", "x"): _row(math.inf, math.inf, math.inf, feasible=0.0)}
    all_found = {("a", "x"): _row(10.0, 9.0, 11.0, feasible=1.0)}
    [bad] = _failed(v.check_tolerance(committed, all_found))
    assert "feasible" in bad.check and bad.committed == "0/5"
    one = {("a", "x"): _row(math.inf, 9.0, math.inf, feasible=0.2)}
    assert not _failed(v.check_tolerance(committed, one))


def test_a_missing_optimiser_or_a_moved_constant_differs():
    committed = _suite({"a": {"x": 1.0, "y": 2.0}})
    rerun = {("a", "x"): {**committed[("a", "x")], "random_median": 720.01}}
    bad = _failed(v.check_tolerance(committed, rerun))
    assert {c.check for c in bad} == {"y: row", "random_median"}
    assert _failed(v.check_exact(committed, rerun))


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=6, unique=True),
    st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=6, unique=True),
)
def test_rank_sum_p_is_scipys_exact_mann_whitney_without_ties(a, b):
    if set(a) & set(b):
        return
    expected = mannwhitneyu(a, b, alternative="two-sided", method="exact").pvalue
    assert v.rank_sum_p(a, b) == pytest.approx(expected, rel=1e-9)
    assert v.rank_sum_p(b, a) == pytest.approx(v.rank_sum_p(a, b), rel=1e-12)


def test_rank_sum_p_counts_infeasible_runs_as_tied_worst():
    assert v.rank_sum_p([math.inf] * 5, [math.inf] * 5) == 1.0
    assert v.rank_sum_p([1, 2, 3, 4, 5], [math.inf] * 5) == pytest.approx(2 / math.comb(10, 5))
    with pytest.raises(ValueError, match="both sides"):
        v.rank_sum_p([], [1.0])


# --- reading committed results -------------------------------------------------------------


def test_the_per_run_values_round_trip_through_the_csv_in_seed_order(tmp_path):
    values = [97.33032878027231, math.inf, 0.1 + 0.2]
    records = [
        {
            "optimizer": "x",
            "seed": s,
            "best_value": val,
            "feasible_found": math.isfinite(val),
            "trace": [[1, val]],
            "wall_time_s": 0.0,
        }
        for s, val in zip([2, 0, 1], values, strict=True)
    ]
    [row] = summarize(records, 1.0)
    assert row.run_values == (values[1], values[2], values[0])
    from mount_env.benchmark.report import write_grouped_csv

    write_grouped_csv(tmp_path / "r.csv", [({"problem": "a", "dim": 3}, [row])])
    back = v.read_table((tmp_path / "r.csv").read_text(encoding="utf-8"))
    assert back[("a", "x")]["run_values"] == row.run_values  # repr: exact, inf included
    assert back[("a", "x")]["dim"] == 3 and back[("a", "x")]["runs"] == 3
    assert isinstance(SummaryRow.__dataclass_fields__["run_values"].default, tuple)


@pytest.mark.parametrize("folder", ["results/suite", "results/compare"])
def test_the_committed_comparisons_give_settings_compare_py_accepts(folder):
    committed = v.read_committed(ROOT / folder)
    settings = comparison.parse_args([*committed.argv(), "--out", "unused"])
    table = v.read_table((ROOT / folder / "results.csv").read_text(encoding="utf-8"))
    assert committed.seeds == 5 and {r["runs"] for r in table.values()} == {5}
    assert set(settings.optimizers) == {o for _, o in table}
    if committed.suite:
        assert settings.problems == tuple(dict.fromkeys(t for t, _ in table))
        assert committed.budget_per_dim == comparison.DEFAULT_BUDGET_PER_DIM
    else:
        assert settings.budget == {r["budget"] for r in table.values()}.pop()


def test_provenance_from_json_or_markdown_decides_the_mode(tmp_path):
    here = {"versions": provenance.package_versions(), "platform": provenance.platform_info()}
    assert v.read_provenance(tmp_path) is None
    assert v.exact_mode(None, here)  # no provenance: tolerance mode
    prov = {"command": "python x", "commit": None, **here}
    (tmp_path / "results.md").write_text("# t\n\n" + provenance.markdown(prov), encoding="utf-8")
    from_md = v.read_provenance(tmp_path)
    assert from_md is not None and v.exact_mode(from_md, here) == []
    (tmp_path / "provenance.json").write_text(json.dumps(prov), encoding="utf-8")
    other = {**prov, "versions": {**prov["versions"], "numpy": "0.0.1"}}
    assert v.exact_mode(v.read_provenance(tmp_path), here) == []
    [why] = v.exact_mode(other, here)
    assert why.startswith("numpy: committed 0.0.1")


# --- end to end: compare.py --verify on a tiny committed-like folder -------------------------


def _call(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = comparison.main(argv)
        except SystemExit as exit_:
            code = exit_.code
    return code, out.getvalue(), err.getvalue()


def _digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.mark.timeout(600)
def test_verify_reruns_a_committed_suite_agrees_and_catches_a_changed_number(tmp_path):
    committed, rerun = tmp_path / "committed", tmp_path / "rerun"
    flags = ["--workers", "1", "--no-progress"]
    code, _, err = _call(
        [
            "--problems",
            "paper",
            "--optimizers",
            "random",
            "--budget",
            "30",
            "--seeds",
            "2",
            "--out",
            str(committed),
            *flags,
        ]
    )
    assert code == 0, err
    (committed / "runs.jsonl").unlink()  # a committed folder has no store
    # As committed before results carried provenance: tolerance mode, since nothing says where
    # the numbers were made.
    (committed / "provenance.json").unlink()
    for md in committed.rglob("results.md"):
        text = md.read_text(encoding="utf-8")
        md.write_text(text.split("## Provenance", 1)[0], encoding="utf-8")
    before = _digest(committed)
    verify = ["--verify", str(committed), "--verify-out", str(rerun), *flags]

    code, out, err = _call(verify)
    assert code == 0, out + err
    assert "Mode: **tolerance**" in out and "no provenance" in out and "All " in out
    for line in v.Tolerances().describe():
        assert line in out
    assert (rerun / "verify.md").read_text(encoding="utf-8") == out
    assert _digest(committed) == before  # the committed folder is only read

    # The same versions and platform: every number must be equal, and is.
    here = {"versions": provenance.package_versions(), "platform": provenance.platform_info()}
    (committed / "provenance.json").write_text(json.dumps(here), encoding="utf-8")
    code, out, _ = _call(verify)
    assert code == 0 and "Mode: **exact**" in out, out

    # A last-bit change of a committed median: exact mode lists it and exits 1.
    lines = (committed / "results.csv").read_text(encoding="utf-8").splitlines()
    header = lines[0].split(",")
    cells = lines[1].split(",")
    i = header.index("median_value")
    cells[i] = repr(float(np.nextafter(float(cells[i]), np.inf)))
    (committed / "results.csv").write_text(
        "\n".join([lines[0], ",".join(cells), *lines[2:]]) + "\n", encoding="utf-8"
    )
    code, out, _ = _call(verify)
    assert code == 1, out
    assert "1 of" in out and "random: median_value" in out and "DIFFERS" in out


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--seeds", "3"], "drop --seeds"),
        (["--problems", "paper", "--out", "x"], "drop --problems, --out"),
        (["--verify-out", "{committed}/inner"], "inside the committed folder"),
    ],
)
def test_verify_refuses_flags_that_choose_the_run_and_writing_into_the_committed_folder(
    tmp_path, extra, needle
):
    extra = [e.format(committed=tmp_path) for e in extra]
    code, _, err = _call(["--verify", str(tmp_path), *extra])
    assert code == 2 and needle in err and err.startswith("error:"), err


def test_verify_needs_a_result_folder_and_verify_out_needs_verify(tmp_path):
    code, _, err = _call(["--verify", str(tmp_path / "nowhere")])
    assert code == 2 and "not a folder" in err
    code, _, err = _call(["--verify", str(tmp_path)])
    assert code == 2 and "no results.md" in err
    code, _, err = _call(["--verify-out", str(tmp_path)])
    assert code == 2 and "needs --verify" in err


def test_the_help_states_every_tolerance():
    code, out, _ = _call(["--help"])
    assert code == 0

    def flat(text: str) -> str:  # argparse wraps lines, also after a hyphen
        return re.sub(r"-\s+", "-", " ".join(text.split()))

    for line in v.Tolerances().describe():
        assert flat(line) in flat(out)


# --- best_known.py --verify: the stored designs re-evaluated ---------------------------------


def test_check_best_known_catches_a_moved_value_and_an_infeasible_design():
    entries = {"a": {"value": 10.0, "design": [0.0]}, "env": {"D_um": 90.0, "design": [1.0]}}
    ok = v.check_best_known(entries, lambda key, x: (entries[key].get("value", 90.0), True))
    assert len(ok) == 4 and not _failed(ok)
    rtol = v.BEST_KNOWN_RTOL
    moved = v.check_best_known(entries, lambda key, x: (10.0 * (1 + 10 * rtol), True))
    assert {(c.table, c.check.split()[0]) for c in _failed(moved)} == {
        ("a", "value"),
        ("env", "value"),
    }
    infeasible = v.check_best_known({"a": entries["a"]}, lambda key, x: (10.0, False))
    [bad] = _failed(infeasible)
    assert bad.check == "design feasible" and bad.rerun == "infeasible"


def test_best_known_verify_re_evaluates_the_stored_designs(tmp_path):
    from mount_env.benchmark import best_known

    stored = json.loads(
        (ROOT / "mount_env" / "problems" / "data" / "best_known.json").read_text(encoding="utf-8")
    )
    path = tmp_path / "best_known.json"
    entries = {k: stored[k] for k in ("i4-car", "mount_env/EngineMount-v0")}
    path.write_text(json.dumps(entries), encoding="utf-8")
    code = best_known.main(["--verify", "--out", str(path)])
    assert code == 0
    entries["i4-car"] = {**entries["i4-car"], "value": entries["i4-car"]["value"] * (1 + 1e-7)}
    path.write_text(json.dumps(entries), encoding="utf-8")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = best_known.main(["--verify", "--out", str(path)])
    assert code == 1 and "i4-car: value within" in out.getvalue()
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert best_known.main(["--verify", "--out", str(path), "--problem", "i4-car"]) == 2
    assert "drop --problem" in err.getvalue()


# --- amortized.py --verify: the committed designs and policies re-evaluated ------------------


@pytest.mark.timeout(900)
def test_amortized_verify_re_evaluates_designs_and_policies_and_catches_a_changed_value(tmp_path):
    # a small run of its own: the committed results/amortized* are family studies of
    # rl_baselines.py since issue 21 (their --verify is tested in test_rl_baselines)
    from test_rl_experiments import TINY_AMORTIZED

    from mount_env.benchmark import amortized

    folder = tmp_path / "amortized"
    with contextlib.redirect_stderr(io.StringIO()):
        amortized.run(amortized.AmortizedSettings(out=folder, **TINY_AMORTIZED))
    results = json.loads((folder / "results.json").read_text(encoding="utf-8"))
    engine = results["engines"][1]
    sac = engine["policies"]["sac"]
    sac["value"] *= 1 + 10 * amortized.POLICY_RTOL  # the committed table claims another value
    (folder / "results.json").write_text(json.dumps(results), encoding="utf-8")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = amortized.main(["--verify", "--out", str(folder)])
    text = out.getvalue()
    assert code == 1, text
    differ = [line for line in text.splitlines() if line.endswith("| DIFFERS |")]
    assert len(differ) == 1 and engine["problem"] in differ[0] and "sac policy" in differ[0]
    untrained = sum(
        f"{a} untrained" in row.get("one_evaluation", {})
        for row in results["engines"]
        for a in ("ppo", "sac")
    )  # designs, ppo and sac per engine, and the untrained policies' checks
    assert text.count("| agrees |") == len(results["engines"]) * 3 + untrained - 1
    assert (folder / "results.json").read_text(encoding="utf-8") == json.dumps(results)


def test_amortized_verify_takes_only_out(tmp_path):
    from mount_env.benchmark import amortized

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert amortized.main(["--verify", "--budgets", "3"]) == 2
        assert amortized.main(["--verify", "--out", str(tmp_path)]) == 2
    assert "drop --budgets 3" in err.getvalue() and "no results.json" in err.getvalue()


@pytest.mark.timeout(900)
def test_refinement_verify_reruns_the_policy_and_catches_a_changed_design_value(tmp_path):
    import shutil

    from mount_env.benchmark import refinement

    folder = tmp_path / "refinement"
    shutil.copytree(ROOT / "results" / "refinement", folder)
    results = json.loads((folder / "results.json").read_text(encoding="utf-8"))
    results["designs"][5]["value"] *= 1 + 1e-6  # a stored design that no longer gives its value
    (folder / "results.json").write_text(json.dumps(results), encoding="utf-8")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = refinement.main(["--verify", "--out", str(folder)])
    text = out.getvalue()
    assert code == 1, text
    [differ] = [line for line in text.splitlines() if line.endswith("| DIFFERS |")]
    assert "stored designs" in differ
    # per start: the trained policy's final and best visited designs, the untrained one's final
    assert text.count("| agrees |") == 3 * len(results["starts"])


# --- reproduce_paper.py --verify: paper.md line by line, or Table 4 and the repeated runs ------

PAPER_MD = (ROOT / "results" / "paper" / "paper.md").read_text(encoding="utf-8")


def _replace_d_row(md: str, section: str, values: list[float]) -> str:
    """``md`` with the D row of section ``section`` (e.g. "5.") set to ``values``."""
    lines, inside = md.splitlines(), False
    for i, line in enumerate(lines):
        if line.startswith("## "):
            inside = line[3:].startswith(section)
        elif inside and line.startswith("| **D"):
            label = line.split("|")[1]
            lines[i] = "|" + label + "|" + "|".join(f" **{x:.2f}** " for x in values) + "|"
    return "\n".join(lines)


def test_check_paper_agrees_with_itself_and_catches_shifted_runs_and_a_moved_table4_value():
    assert not _failed(v.check_paper(PAPER_MD, PAPER_MD))
    [d_row] = [r for r in v.section_rows(PAPER_MD, "5.") if r[0].startswith("**D")]
    runs = [float(c.strip("*")) for c in d_row[1:]]
    assert len(runs) == 5
    worse = _replace_d_row(PAPER_MD, "5.", [r + 50.0 for r in runs])  # every run worse
    [bad] = _failed(v.check_paper(PAPER_MD, worse))
    assert bad.table == "section 5 (repeated runs)" and "rank-sum" in bad.check
    mixed = _replace_d_row(PAPER_MD, "5.", [runs[0] + 50.0, *runs[1:]])  # one run moved
    assert not _failed(v.check_paper(PAPER_MD, mixed))
    moved = PAPER_MD.replace("| paper-run-2 | 92.22 |", "| paper-run-2 | 92.25 |")
    assert moved != PAPER_MD
    [bad] = _failed(v.check_paper(PAPER_MD, moved))
    assert bad.check.startswith("paper-run-2")
    rounded = PAPER_MD.replace("| paper-run-2 | 92.22 |", "| paper-run-2 | 92.23 |")
    assert not _failed(v.check_paper(PAPER_MD, rounded))  # a hundredth: rounding


def test_check_lines_exact_ignores_only_the_provenance_section():
    prov = provenance.markdown({"command": "c", "commit": "abc", "versions": {}, "platform": {}})
    other = provenance.markdown({"command": "d", "commit": "def", "versions": {}, "platform": {}})
    a = PAPER_MD + "\n" + prov
    assert not _failed(v.check_lines_exact(a, PAPER_MD + "\n" + other, "paper.md"))
    changed = a.replace("90.52 (90.70, 91.00)", "90.52 (90.70, 91.01)")
    assert changed != a
    [bad] = _failed(v.check_lines_exact(a, changed, "paper.md"))
    assert "91.00" in bad.committed and "91.01" in bad.rerun


def test_reproduce_paper_verify_refuses_flags_that_choose_the_run(tmp_path):
    from mount_env.benchmark import paper

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert paper.main(["--verify", str(ROOT / "results" / "paper"), "--budget", "10"]) == 2
        assert paper.main(["--verify", str(tmp_path)]) == 2
        assert paper.main(["--verify-out", str(tmp_path)]) == 2
    text = err.getvalue()
    assert "drop --budget" in text and "no paper.md" in text and "needs --verify" in text


def test_the_provenance_of_a_paper_md_is_read(tmp_path):
    """reproduce_paper.py writes its provenance into paper.md, not results.md."""
    prov = provenance.collect("python experiments/reproduce_paper.py")
    (tmp_path / "paper.md").write_text(
        "# The paper\n\n" + provenance.markdown(prov), encoding="utf-8"
    )
    found = v.read_provenance(tmp_path)
    assert found is not None and found["versions"]["numpy"] == prov["versions"]["numpy"]
    assert found["platform"]["cpu"] == prov["platform"]["cpu"]

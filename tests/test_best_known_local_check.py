"""``best_known.py --verify --local-check``: an independent local search from every best known.

The search (SLSQP on the epigraph form, central-difference jacobians of the values) does not use
the kernel's derivatives, so it checks the polish that made the best knowns, not only its
certificate: a stored design that such a search improves by more than 0.1 % is not a local
optimum and fails.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from mount_env import problems
from mount_env.benchmark import best_known
from mount_env.benchmark.comparison import BEST_KNOWN_PATH, read_best_known
from mount_env.problems.certify import finite_difference_check


def _file_with(tmp_path, key: str, entry: dict) -> str:
    path = tmp_path / "best_known.json"
    path.write_text(json.dumps({key: entry}), encoding="utf-8")
    return str(path)


PAPER = "mount_env/EngineMount-v0"  # the paper problem's entry is its environment's (D_um)


def _paper_entry() -> dict:
    return dict(read_best_known(BEST_KNOWN_PATH)[PAPER])


def test_the_paper_best_known_passes_the_local_check(tmp_path, capsys):
    out = _file_with(tmp_path, PAPER, _paper_entry())
    assert best_known.main(["--verify", "--local-check", "--out", out]) == 0
    report = capsys.readouterr().out
    assert "FD-SLSQP from it gains <= 0.1%" in report and "## Provenance" in report


def _moved_off_the_optimum() -> np.ndarray:
    """The paper best known moved by ±0.05 (normalised) on every variable, signs seeded."""
    problem = problems.get("paper")
    x = problem.space.to_normalized(np.asarray(_paper_entry()["design"]))
    signs = np.random.default_rng(0).choice([-1.0, 1.0], size=x.size)
    return problem.space.to_physical(np.clip(x + 0.05 * signs, -1.0, 1.0))


def test_the_search_gets_back_to_the_best_known_from_a_design_moved_off_it():
    problem = problems.get("paper")
    best = _paper_entry()["D_um"]
    found = finite_difference_check(problem, _moved_off_the_optimum())
    assert found.start_value > 1.1 * best  # a design that is clearly not a local optimum
    assert found.improvement > best_known.LOCAL_CHECK_GAIN
    # the finite-difference search and the gradient polish that made the best known are
    # independent; from a start this close they meet in the same optimum (both stop within
    # 1e-3: their stopping tests differ)
    assert found.value == pytest.approx(best, rel=1e-3)
    assert problem.evaluate(np.asarray(found.design)).feasible[0]


def test_a_stored_design_that_is_not_a_local_optimum_fails_the_check(tmp_path, capsys):
    moved = _moved_off_the_optimum()
    entry = {
        **_paper_entry(),
        "design": moved.tolist(),
        "D_um": float(problems.get("paper").evaluate(moved).value[0]),
    }
    out = _file_with(tmp_path, PAPER, entry)
    assert best_known.main(["--verify", "--local-check", "--out", out]) == 1
    rows = [
        line
        for line in capsys.readouterr().out.splitlines()
        if line.startswith("|") and "FD-SLSQP" in line
    ]
    assert len(rows) == 1 and rows[0].split("|")[-2].strip() == "DIFFERS", rows


def test_local_check_needs_verify(capsys):
    assert best_known.main(["--local-check", "--problem", "paper"]) == 2
    assert "--local-check" in capsys.readouterr().err


@pytest.mark.slow
def test_every_committed_best_known_passes_the_local_check(capsys):
    # minutes: every problem's stored design, as `best_known.py --verify --local-check` does
    assert best_known.main(["--verify", "--local-check"]) == 0, capsys.readouterr().out

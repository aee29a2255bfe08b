"""Where the experiment scripts write (issues 18 and 19): a git-ignored ``out/`` by default,
committed results only with ``--update``, and a best known that only gets better.

The last test copies the tracked files of this checkout into a fresh git repository, runs every
script it can run in seconds there with its default output, and checks that ``git status`` stays
empty: nothing a quick run writes lands in a tracked file or an untracked, unignored one.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mount_env.benchmark import (
    amortized,
    best_known,
    comparison,
    outputs,
    paper,
    refinement,
    rl_baselines,
)

ROOT = Path(__file__).resolve().parents[1]
GIT = shutil.which("git")
needs_git = pytest.mark.skipif(
    GIT is None or not (ROOT / ".git").exists(), reason="needs git and a git checkout"
)


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "experiments" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _run_main(main, argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as stop:  # argparse
            code = stop.code
    return code, err.getvalue()


# --- the policy --------------------------------------------------------------------------------


def test_a_place_outside_the_repository_is_taken_as_given(tmp_path):
    assert outputs.committed_reason(tmp_path / "new") == ""
    assert outputs.resolve_out(tmp_path / "new", "unused", update=False) == tmp_path / "new"
    assert outputs.resolve_out(None, tmp_path / "d", update=False) == tmp_path / "d"


@pytest.mark.parametrize("below", ["", "suite", "suite/paper", "a-new-folder", "best_known.json"])
def test_anything_under_results_is_refused_without_update(below):
    path = outputs.RESULTS_DIR / below
    with pytest.raises(ValueError, match="--update") as refused:
        outputs.resolve_out(path, "unused", update=False)
    assert str(path) in str(refused.value) and "--out" in str(refused.value)
    assert outputs.resolve_out(path, "unused", update=True) == path


@needs_git
def test_a_folder_with_a_tracked_file_is_refused_and_an_ignored_one_is_not(tmp_path):
    def git(*args: str) -> None:
        subprocess.run([GIT, "-C", str(tmp_path), *args], check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / ".gitignore").write_text("out/\n")
    (tmp_path / "kept").mkdir()
    (tmp_path / "kept" / "table.md").write_text("committed\n")
    git("add", "-A")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "x")
    (tmp_path / "out" / "x").mkdir(parents=True)
    assert outputs.tracked_files(tmp_path / "kept") == ["kept/table.md"]
    with pytest.raises(ValueError, match=r"git tracks kept/table.md.*--update"):
        outputs.resolve_out(tmp_path / "kept", "unused", update=False)
    assert outputs.resolve_out(tmp_path / "out" / "x", "unused", update=False)
    assert outputs.resolve_out(tmp_path / "elsewhere", "unused", update=False)


def test_every_default_output_is_under_the_git_ignored_out_folder():
    defaults = [
        comparison.DEFAULT_OUT,
        comparison.DEFAULT_SUITE_OUT,
        paper.DEFAULT_OUT,
        amortized.DEFAULT_OUT,
        refinement.DEFAULT_OUT,
        rl_baselines.DEFAULT_OUT,
        rl_baselines.TABLE_OUT,
        best_known.SCRATCH_OUT,
        _script("calibrate_problems").DEFAULT_OUT,
        _script("plot_engines").DEFAULT_OUT,
    ]
    assert all(path.parts[0] == "out" for path in defaults), defaults
    assert len(set(defaults)) == len(defaults)
    assert "out/" in (ROOT / ".gitignore").read_text().splitlines()


SCRIPT_CASES = [
    (comparison.main, ["--env", comparison.DEFAULT_ENV, "--no-progress"], "results/compare"),
    (comparison.main, ["--problems", "paper", "--no-progress"], "results/suite"),
    (paper.main, ["--no-progress"], "results/paper"),
    (amortized.main, ["--no-progress"], "results/amortized"),
    (refinement.main, ["--no-progress"], "results/refinement"),
    (rl_baselines.main, ["--no-progress"], "results/amortized"),
    (rl_baselines.main, ["--family", "cars", "--no-progress"], "results/amortized-cars"),
    (rl_baselines.main, ["--table", "results/amortized"], "results/rl-baselines"),
    (_script("calibrate_problems").main, ["--problems", "i4-car"], "results/problems"),
    (_script("plot_engines").main, [], "results/engines"),
]


@pytest.mark.parametrize(("main", "argv", "folder"), SCRIPT_CASES)
def test_every_script_refuses_committed_results_without_update(main, argv, folder):
    committed = ROOT / folder
    before = sorted(p.name for p in committed.rglob("*")) if committed.exists() else []
    code, stderr = _run_main(main, [*argv, "--out", str(committed)])
    assert code == 2, stderr
    assert "error:" in stderr and str(committed) in stderr and "--update" in stderr, stderr
    assert "Traceback" not in stderr
    after = sorted(p.name for p in committed.rglob("*")) if committed.exists() else []
    assert after == before


def test_update_lets_a_script_write_into_committed_results():
    out = ROOT / "results" / "compare"
    settings = comparison.parse_args(
        ["--env", comparison.DEFAULT_ENV, "--out", str(out), "--update"]
    )
    assert settings.out == out
    assert paper.parse_args(["--out", str(ROOT / "results/paper"), "--update"]).out.name == "paper"


# --- a fresh clone stays clean -----------------------------------------------------------------


TINY_REFINEMENT = [
    *("--steps", "2", "--train-steps", "ppo=32", "--n-envs", "2", "--test-starts", "1"),
    *("--budget-multiples", "1", "--baseline-seeds", "1"),
]
"""refinement.py in seconds: a few training steps on two sub-environments, one test start, the
smallest budget and one baseline seed; the same training, evaluation and report."""
TINY_AMORTIZED = [
    *("--train-steps", "ppo=32,sac=8", "--n-envs", "2", "--test-engines", "1"),
    *("--budgets", "1", "--baseline-seeds", "1"),
]
"""amortized.py in seconds, as :data:`TINY_REFINEMENT` (one held-out engine)."""
TINY_RL_BASELINES = [
    *("--algorithms", "sac", "--train-steps", "sac=8", "--physics-evaluations", "8"),
    *("--train-seeds", "0", "--n-test", "1", "--n-validation", "1", "--curve-points", "1"),
    *("--reference-budget", "4", "--reference-seeds", "0", "--polish-rounds", "0"),
]
"""rl_baselines.py in seconds: one seed of SAC and of the physics network, a few steps each, one
engine per split, 4-evaluation reference runs and no polish round; the same report."""

QUICK_RUNS = [
    # the search: a worse D than the committed one must leave results/best_known.json
    ["experiments/best_known.py", "--env", "mount_env/EngineMount-v0", "--budget", "10"],
    ["experiments/compare.py", "--problem", "paper", "--optimizers", "random", "--budget", "20"],
    ["experiments/compare.py", "--problems", "paper", "--optimizers", "random", "--budget", "20"],
    ["experiments/reproduce_paper.py", "--budget", "20", "--seeds", "1", "--runs", "1"],
    ["experiments/calibrate_problems.py", "--problems", "i4-car", "--random", "20"],
    ["experiments/plot_engines.py"],
    ["experiments/refinement.py", *TINY_REFINEMENT],
    ["experiments/amortized.py", *TINY_AMORTIZED],
    ["experiments/rl_baselines.py", *TINY_RL_BASELINES],
]
RUN_FLAGS = {
    "best_known.py": ["--starts", "1", "--workers", "1", "--no-progress", "--no-polish"],
    "compare.py": ["--seeds", "1", "--workers", "1", "--no-progress"],
    "reproduce_paper.py": ["--workers", "1", "--no-progress"],
    "calibrate_problems.py": ["--budget", "20", "--seeds", "1"],
    "plot_engines.py": [],
    "refinement.py": ["--no-progress"],
    "amortized.py": ["--no-progress"],
    "rl_baselines.py": ["--no-progress"],
}


def tracked_copy(dest: Path) -> Path:
    """``dest`` holding a copy of every file git tracks in this checkout, as it is now
    (uncommitted edits included): a place where a script may write as in a fresh clone."""
    listed = subprocess.run(
        [GIT, "-C", str(ROOT), "ls-files", "-z"], capture_output=True, check=True
    ).stdout.decode()
    for name in filter(None, listed.split("\0")):
        source = ROOT / name
        if source.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, dest / name)
    return dest


@needs_git
@pytest.mark.timeout(900)
def test_quick_runs_of_every_script_leave_a_fresh_clone_clean(tmp_path):
    """The tracked files of this checkout (as they are, uncommitted edits included) in a new
    repository; each script run with its default output; ``git status --porcelain`` empty."""
    clone = tracked_copy(tmp_path / "clone")

    def git(*args: str) -> str:
        done = subprocess.run(
            [GIT, "-C", str(clone), *args], capture_output=True, text=True, check=True
        )
        return done.stdout

    git("init", "-q")
    git("add", "-A")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "snapshot")
    assert git("status", "--porcelain") == ""
    env = {**os.environ, "PYTHONPATH": str(clone), "MPLBACKEND": "Agg"}
    for command in QUICK_RUNS:
        flags = RUN_FLAGS[Path(command[0]).name]
        done = subprocess.run(
            [sys.executable, *command, *flags],
            cwd=clone,
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert done.returncode == 0, (command, done.stderr[-3000:])
        assert git("status", "--porcelain") == "", (command, git("status", "--porcelain"))
    assert (clone / "out" / "best_known" / best_known.STORE_NAME).is_file()
    stored = comparison.BEST_KNOWN_PATH.relative_to(ROOT)
    assert (clone / stored).read_bytes() == (ROOT / stored).read_bytes()

"""The experiment scripts' flags: every bad value exits 2 with a message naming the flag or the
file, before anything runs; option syntax; one process per store; read-only stores; committed
tables that do not change with the machine."""

from __future__ import annotations

import contextlib
import importlib.metadata
import io
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest
from filelock import FileLock

from mount_env.benchmark import best_known, comparison, paper
from optimizers import registry

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["--budget", "60", "--seeds", "1", "--workers", "1", "--no-progress"]

MAINS = {"compare": comparison.main, "reproduce_paper": paper.main, "best_known": best_known.main}


def _call(script: str, argv: list[str]) -> tuple[int, str, str]:
    if script == "compare" and not {"--env", "--problem", "--problems"} & set(argv):
        argv = ["--env", comparison.DEFAULT_ENV, *argv]  # the one-environment mode, not the suite
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = MAINS[script](argv)
        except SystemExit as exit_:  # argparse
            code = exit_.code
    return code, out.getvalue(), err.getvalue()


def _fails(script: str, argv: list[str], *needles: str) -> str:
    code, _, stderr = _call(script, argv)
    assert code == 2, (argv, stderr)
    for needle in needles:
        assert needle in stderr, (argv, needle, stderr)
    assert "Traceback" not in stderr
    return stderr


# --- compare.py: optimisers and their options ------------------------------------------------


@pytest.mark.parametrize(
    ("value", "needles"),
    [
        ("random,random", ["--optimizers", "'random' is listed twice"]),
        ("aca, aca(p_m=0.05)", ["--optimizers", "'aca(p_m=0.05)' is the same as 'aca'"]),
        ("aca(p_m=2)", ["--optimizers", "option 'p_m'=2 is not allowed", "[0, 1]"]),
        ("aca(nope=1)", ["--optimizers", "unknown option(s) 'nope'"]),
        ("aca(p_m=0.02", ["--optimizers", "cannot read"]),
        ("aca(0.02)", ["--optimizers", "NAME(option=value, ...)"]),
        ("nosuch", ["--optimizers", "unknown optimiser 'nosuch'"]),
        (",", ["--optimizers", "no optimiser named"]),
    ],
)
def test_bad_optimiser_lists_exit_2_before_anything_runs(tmp_path, value, needles):
    out = tmp_path / "cmp"
    _fails("compare", ["--optimizers", value, *SMALL, "--out", str(out)], *needles)
    assert not out.exists()


def test_options_on_the_command_line_run_shown_and_keyed(tmp_path):
    out = tmp_path / "cmp"
    flags = ["--optimizers", "random, random(batch_size=8, sampler='sobol')", "--seeds", "2"]
    code, stdout, stderr = _call(
        "compare", [*flags, "--budget", "64", "--no-progress", "--out", str(out)]
    )
    assert code == 0, stderr
    assert "4 run(s) executed" in stderr
    assert "| random(batch_size=8, sampler='sobol') | 2 |" in stdout
    assert "| random | 2 |" in stdout
    records = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    options = sorted(json.dumps(r["resolved_options"], sort_keys=True) for r in records)
    assert options == sorted(
        [json.dumps({"batch_size": 64, "sampler": "uniform"}, sort_keys=True)] * 2
        + [json.dumps({"batch_size": 8, "sampler": "sobol"}, sort_keys=True)] * 2
    )
    assert len({r["key"] for r in records}) == 4


def test_parse_optimizer_list_splits_at_top_level_commas_only():
    parsed = comparison.parse_optimizer_list("a, b(x=1, y=(2, 3)), c(s='p,q')")
    assert parsed == [("a", {}), ("b", {"x": 1, "y": (2, 3)}), ("c", {"s": "p,q"})]


@pytest.fixture
def broken_plugin(monkeypatch):
    """A real entry point whose module does not exist, in a scratch copy of the registry."""
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    monkeypatch.setattr(registry, "_LOADED_ENTRY_POINTS", set(registry._LOADED_ENTRY_POINTS))
    if hasattr(registry, "_BROKEN"):
        monkeypatch.setattr(registry, "_BROKEN", {})
    point = importlib.metadata.EntryPoint(
        name="ghost-walk",
        value="no_such_module_for_mount_env:Walk",
        group=registry.ENTRY_POINT_GROUP,
    )
    monkeypatch.setattr(registry, "_entry_points", lambda: [point])
    return "ghost-walk"


def test_a_broken_plugin_named_exits_2_and_the_default_list_skips_it(tmp_path, broken_plugin):
    out = tmp_path / "cmp"
    _fails(
        "compare",
        ["--optimizers", f"random,{broken_plugin}", *SMALL, "--out", str(out)],
        "--optimizers",
        f"optimiser {broken_plugin!r} cannot be used",
        "no_such_module_for_mount_env",
    )
    assert not out.exists()
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        usable = comparison._usable_optimizers()
    assert broken_plugin not in usable and {"aca", "random", "cmaes"} <= set(usable)
    assert f"skipping broken optimiser {broken_plugin!r}" in err.getvalue()


# --- output paths ------------------------------------------------------------------------------


def _bad_outs(tmp_path: Path) -> list[tuple[str, list[str]]]:
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    return [
        ("", ["--out", "must not be empty"]),
        (str(a_file), ["--out", "is a file, not a folder"]),
        ("/proc/mount-env-test/out", ["--out", "cannot create this folder"]),
        ("/sys/kernel/mount-env-test", ["--out", "cannot create this folder"]),
    ]


@pytest.mark.parametrize("script", ["compare", "reproduce_paper"])
def test_bad_out_folders_exit_2_naming_the_flag(tmp_path, script):
    flags = ["--optimizers", "random", *SMALL] if script == "compare" else [*SMALL, "--runs", "1"]
    for value, needles in _bad_outs(tmp_path):
        _fails(script, [*flags, "--out", value], *needles)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


@pytest.mark.parametrize(
    ("flags", "needles"),
    [
        (["--env", "nosuch/Env-v0"], ["--env", "unknown environment 'nosuch/Env-v0'"]),
        (["--env", "CartPole-v1"], ["--env", "not a one-step design environment"]),
        (
            ["--env", "mount_env/EngineMountRefine-v0"],
            ["--env", "'mount_env/EngineMountRefine-v0' is not a one-step design environment"],
        ),
        (["--starts", "0"], ["--starts must be an integer >= 1"]),
        (["--worker-timeout", "-1"], ["--worker-timeout must be a number of seconds > 0"]),
        (["--job-timeout", "0"], ["--job-timeout must be a number of seconds > 0, got 0.0"]),
    ],
)
def test_best_known_refuses_bad_flags_before_searching(tmp_path, flags, needles):
    out = tmp_path / "best_known.json"
    _fails("best_known", [*flags, "--budget", "50", "--out", str(out)], *needles)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("{not json", "cannot be read as JSON"),
        ("[1, 2]", "must hold a JSON object"),
        ('{"mount_env/EngineMount-v0": {"D_um": NaN}}', "needs a finite 'D_um' > 0"),
    ],
)
def test_best_known_refuses_an_out_file_it_cannot_update(tmp_path, content, needle):
    out = tmp_path / "best_known.json"
    out.write_text(content)
    _fails(
        "best_known",
        ["--env", comparison.DEFAULT_ENV, "--budget", "50", "--starts", "1", "--out", str(out)],
        "--out",
        str(out),
        needle,
    )
    assert out.read_text() == content and sorted(tmp_path.iterdir()) == [out]
    _fails("best_known", ["--budget", "50", "--out", str(tmp_path)], "--out", "is a folder")
    _fails("best_known", ["--problem", "i4-car", "--out", str(out)], "--out", needle)


def test_best_known_writes_and_keeps_other_environments(tmp_path, monkeypatch):
    from mount_env.problems import certify

    full = certify.polish  # two short rounds: that every end is polished is the point here
    monkeypatch.setattr(certify, "polish", lambda p, x0: full(p, x0, rounds=2, iterations=10))
    out = tmp_path / "best_known.json"
    other = {"elsewhere/Env-v0": {"D_um": 1.5}}
    out.write_text(json.dumps(other))
    code, stdout, stderr = _call(
        "best_known",
        [
            *("--env", comparison.DEFAULT_ENV, "--budget", "60", "--starts", "2"),
            *("--workers", "1", "--no-progress", "--out", str(out)),
        ],
    )
    assert code == 0, stderr
    entries = json.loads(out.read_text())
    assert entries["elsewhere/Env-v0"] == other["elsewhere/Env-v0"]
    entry = entries["mount_env/EngineMount-v0"]
    assert len(entry["all_starts_D_um"]) == 2
    # the best of the CMA-ES starts and of their polished ends (the polish only improves)
    assert entry["D_um"] == min(*entry["all_starts_D_um"], *entry["polish"]["values"])
    assert entry["command"].endswith(
        f"--env {comparison.DEFAULT_ENV} --budget 60 --starts 2 --gradient-starts 4"
    )
    assert f"{entry['D_um']:.4f} µm" in stdout
    assert len((tmp_path / "best_known_runs.jsonl").read_text().splitlines()) == 2


def test_a_corrupt_best_known_file_is_named_and_nothing_runs(tmp_path):
    bad = tmp_path / "best_known.json"
    bad.write_text('{"mount_env/EngineMount-v0": ')
    out = tmp_path / "cmp"
    settings = comparison.ComparisonSettings(
        optimizers=("random",),
        budget=40,
        seeds=1,
        env_id=comparison.DEFAULT_ENV,
        out=out,
        workers=1,
        progress=False,
        best_known_path=bad,
    )
    with pytest.raises(ValueError, match=f"best-known file {bad} cannot be read as JSON"):
        comparison.run(settings)
    assert not out.exists()


# --- one process per store; read-only stores -------------------------------------------------


# The lock is the shared store's (mount_env.benchmark.store): make test checks it through compare
# (a tiny run); reproduce_paper's tiny run draws its figures, which takes a while.
@pytest.mark.parametrize(
    "script", ["compare", pytest.param("reproduce_paper", marks=pytest.mark.slow)]
)
def test_a_store_in_use_by_another_run_is_refused(tmp_path, script):
    out = tmp_path / "out"
    out.mkdir()
    flags = ["--optimizers", "random", *SMALL] if script == "compare" else [*SMALL, "--runs", "1"]
    with FileLock(str(out / "runs.jsonl.lock")):
        _fails(script, [*flags, "--out", str(out)], "is in use by another run", "runs.jsonl.lock")
    assert not (out / "runs.jsonl").exists()
    code, _, stderr = _call(script, [*flags, "--out", str(out)])  # free again
    assert code == 0, stderr


@contextlib.contextmanager
def read_only(path: Path):
    """Make a file or folder read-only even for root (chattr +i), or skip."""
    if os.geteuid() != 0:
        mode = path.stat().st_mode
        path.chmod(0o555 if path.is_dir() else 0o444)
        try:
            yield
        finally:
            path.chmod(mode)
        return
    chattr = shutil.which("chattr")
    if chattr is None or subprocess.run([chattr, "+i", str(path)], capture_output=True).returncode:
        pytest.skip("running as root without chattr +i: cannot make a read-only store")
    try:
        yield
    finally:
        subprocess.run([chattr, "-i", str(path)], check=True)


def test_a_read_only_store_is_refused_before_any_run(tmp_path):
    out = tmp_path / "cmp"
    flags = ["--optimizers", "random", "--budget", "60", "--workers", "1", "--no-progress"]
    assert _call("compare", [*flags, "--seeds", "1", "--out", str(out)])[0] == 0
    store = out / "runs.jsonl"
    before = store.read_bytes()
    with read_only(store):
        stderr = _fails(
            "compare", [*flags, "--seeds", "2", "--out", str(out)], "not writable", str(store)
        )
        assert "run(s) executed" not in stderr
    assert store.read_bytes() == before


def test_a_read_only_output_folder_is_refused_before_any_run(tmp_path):
    out = tmp_path / "cmp"
    out.mkdir()
    with read_only(out):
        _fails(
            "compare",
            ["--optimizers", "random", *SMALL, "--out", str(out)],
            str(out),
            "not writable",
        )
    assert list(out.iterdir()) == []


# --- committed tables are deterministic ------------------------------------------------------


def test_the_committed_tables_do_not_depend_on_the_machine_and_timings_are_ignored(tmp_path):
    flags = ["--optimizers", "random,aca", "--budget", "200", "--seeds", "2", "--no-progress"]
    for name, workers in (("serial", "1"), ("pool", "2")):
        code, _, stderr = _call(
            "compare", [*flags, "--workers", workers, "--out", str(tmp_path / name)]
        )
        assert code == 0, stderr
    for name in ("results.csv", "convergence.png", "ecdf.png"):
        assert (tmp_path / "serial" / name).read_bytes() == (tmp_path / "pool" / name).read_bytes()
    # results.md: the same tables; its provenance differs in the command line alone
    serial, pool = ((tmp_path / n / "results.md").read_text() for n in ("serial", "pool"))
    (tables, prov), (pool_tables, pool_prov) = (t.split("## Provenance") for t in (serial, pool))
    assert tables == pool_tables
    assert [ln for ln in prov.splitlines() if not ln.startswith("- command:")] == [
        ln for ln in pool_prov.splitlines() if not ln.startswith("- command:")
    ]
    assert "wall time /" not in serial
    assert "wall_time" not in (tmp_path / "serial" / "results.csv").read_text()
    timings = (tmp_path / "serial" / "timings.md").read_text()
    assert "| aca | 2 |" in timings and "wall time" in timings
    assert "median_wall_time_s" in (tmp_path / "serial" / "timings.csv").read_text()
    git = shutil.which("git")
    if git is not None and (ROOT / ".git").exists():
        for path in (
            "results/compare/timings.md",
            "results/compare/timings.csv",
            "results/compare/runs.jsonl.lock",
            "results/compare/runs.rejected.jsonl",
            "out/compare/results.md",  # every script's default output
        ):
            ignored = subprocess.run([git, "check-ignore", "-q", path], cwd=ROOT)
            assert ignored.returncode == 0, f"{path} is not git-ignored"

"""The manual under docs/ (issue 22, item 2): it builds warning-free, every page is in its
navigation, every Python block of every page runs, and every command it shows is one that works.

Commands: a shell command of the manual (a ``sh``/``bash`` block or an inline ``python ...``
span) runs, its script's own file and ``main`` end to end, from a copy of the checkout where it
may write: as written when it is quick, with the flags of :data:`SHRINK` appended when it is
long (its as-written run is a slow test where that takes minutes, not hours); ``--verify DIR``
of a full rerun checks DIR's settings and verifies a small result of the same kind.
``python -m mount_env`` runs; ``make`` targets run as ``make -n``; ``pip install`` names a path
or an extra that exists; rl-zoo3's command is trained by tests/test_rl_zoo.py, and the Dask
commands start a cluster in a slow test (tests/test_suite_compare.py runs a suite on one).
"""

from __future__ import annotations

import importlib.util
import os
import re
import runpy
import shlex
import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest
import tomllib
import yaml
from test_outputs import TINY_AMORTIZED, TINY_REFINEMENT, TINY_RL_BASELINES

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.glob("*.md"))
QUICK = {r"total_timesteps=[\d_]+": "total_timesteps=256"}
"""What a test changes in a page's Python before running it: the SB3 example trains for 20k
steps; the same code with fewer steps keeps the test short."""
PLACEHOLDERS = {"NAME": "i4-car", "HOST": "localhost", "PORT": "8786"}


def blocks(text: str, languages: str) -> list[str]:
    return re.findall(rf"```(?:{languages})\n(.*?)```", text, flags=re.DOTALL)


def page(name: str) -> str:
    return (DOCS / name).read_text(encoding="utf-8")


@cache
def run_page(name: str) -> list[str]:
    """Run every Python block of ``docs/name`` in order, in one fresh interpreter; its lines."""
    script = "\n\n".join(blocks(page(name), "python"))
    for pattern, quick in QUICK.items():
        script = re.sub(pattern, quick, script)
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT, timeout=280
    )
    assert result.returncode == 0, f"docs/{name}: " + result.stderr[-3000:]
    return result.stdout.splitlines()


# --- the build ----------------------------------------------------------------------------------


def test_every_page_is_in_the_navigation_and_nothing_else():
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))
    listed = [next(iter(entry.values())) for entry in config["nav"]]
    assert sorted(listed) == sorted(p.name for p in PAGES)


@pytest.mark.timeout(120)
def test_the_manual_builds_without_a_warning(tmp_path):
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    result = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=110,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "WARNING" not in result.stderr, result.stderr[-3000:]
    for name in PAGES:
        built = tmp_path / ("" if name.stem == "index" else name.stem) / "index.html"
        assert built.is_file(), name
    # the hook copies the pictures the pages show from results/, and the API page is rendered
    assert (tmp_path / "results" / "suite" / "ecdf.png").is_file()
    reference = (tmp_path / "reference" / "index.html").read_text(encoding="utf-8")
    assert "car_space" in reference and "optimize" in reference


def test_make_docs_builds_strictly_into_a_git_ignored_folder():
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    recipe = makefile.split("\ndocs:", 1)[1].split("\n\n", 1)[0]
    assert "mkdocs build --strict --site-dir out/site" in recipe
    assert "out/" in (ROOT / ".gitignore").read_text(encoding="utf-8").splitlines()


def test_a_link_to_a_missing_repository_file_fails_the_build(tmp_path):
    """The hook turns a dead link out of docs/ into a warning, which --strict refuses."""
    spec = importlib.util.spec_from_file_location("docs_hooks", ROOT / "tools" / "docs_hooks.py")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)
    assert (
        hooks._outside("problems.md", "../results/suite/results.md") == "results/suite/results.md"
    )
    assert hooks._outside("problems.md", "engines.md#defining") is None
    assert hooks._outside("problems.md", "https://example.org/x") is None

    class Page:
        class file:  # what MkDocs passes: page.file.src_uri
            src_uri = "problems.md"

    with pytest.raises(AssertionError):
        with _no_warnings(hooks.log):
            hooks.on_page_markdown("[x](../no/such/file.md)", Page, {}, None)
    text = hooks.on_page_markdown("[the suite](../results/suite/results.md)", Page, {}, None)
    assert text == "the suite (`results/suite/results.md`)"
    shown = hooks.on_page_markdown("![ecdf](../results/suite/ecdf.png)", Page, {}, None)
    assert shown == "![ecdf](results/suite/ecdf.png)"


class _no_warnings:
    def __init__(self, logger):
        self.logger, self.seen = logger, []

    def __enter__(self):
        self.handler = type("H", (__import__("logging").Handler,), {"emit": self._emit})()
        self.logger.addHandler(self.handler)

    def _emit(self, record):
        self.seen.append(record)

    def __exit__(self, *exc):
        self.logger.removeHandler(self.handler)
        assert not self.seen, [r.getMessage() for r in self.seen]


# --- the Python blocks --------------------------------------------------------------------------


@pytest.mark.timeout(300)
@pytest.mark.parametrize("name", [p.name for p in PAGES if blocks(p.read_text("utf-8"), "python")])
def test_every_python_block_of_the_page_runs(name):
    run_page(name)


def test_the_rk45_example_shows_the_promised_agreement_to_1e_6():
    gap = float(run_page("getting-started.md")[-1])  # its last line: RK45's D over the harmonic
    assert abs(gap) < 1e-6


def test_the_environment_page_steps_a_paper_design_and_trains_ppo():
    lines = run_page("environments.md")
    assert "free rotations: 0" in lines
    reward = float(next(line for line in lines if line.startswith("reward ")).split()[1])
    assert -100.0 < reward < -90.0  # a Table 4 design: D of about 93 µm
    assert any(line.startswith("PPO design: D =") for line in lines)


def test_the_sb3_example_is_ten_lines():
    sb3 = next(b for b in blocks(page("environments.md"), "python") if "stable_baselines3" in b)
    assert len([line for line in sb3.splitlines() if line.strip()]) <= 12


def test_the_optimiser_examples_register_and_run_both_protocols():
    text = page("optimizers.md")
    assert (
        "class GaussianWalk(AskTellOptimizer)" in text and "class CompassSearch(Optimizer)" in text
    )
    assert "optimize(self, objective, env=None)" in text
    assert "tell(self, X, values, constraints=None)" in text
    value, evaluations = run_page("optimizers.md")[-1].split()[:2]
    assert float(value) < 1e-3 and int(evaluations) == 500


def test_the_manual_says_which_environments_offer_constrained_batch():
    """Issue 22: the page said the environments "do not yet" offer it; every design env does."""
    import gymnasium as gym

    import mount_env  # noqa: F401  (registers the environments)
    import optimizers

    text = re.sub(r"\s+", " ", page("optimizers.md"))
    assert "do not yet" not in text
    for env_id in ("mount_env/EngineMount-v0", "mount_env/EngineMountRandomized-v0"):
        env = gym.make(env_id, problem="i4-car")
        assert optimizers.is_design_env(env) and hasattr(env.unwrapped, "constrained_batch")
        assert f"`{env_id.split('/')[1]}`" in text
        env.close()


# --- the other blocks ---------------------------------------------------------------------------


def test_every_toml_block_is_a_real_example_projects_entry_point():
    examples = [p.read_text("utf-8") for p in (ROOT / "examples").glob("*/pyproject.toml")]
    shown = [b for p in PAGES for b in blocks(p.read_text("utf-8"), "toml")]
    assert shown
    for block in shown:
        tomllib.loads(block)  # it parses
        assert any(block.strip() in example for example in examples), block


def _commands() -> list[tuple[str, str]]:
    """(page, command) of every shell command of the manual, comments and continuations gone."""
    found = []
    for path in PAGES:
        text = path.read_text(encoding="utf-8")
        for block in blocks(text, "sh|bash|console"):
            for line in block.replace("\\\n", " ").splitlines():
                command = line.split(" #", 1)[0].strip().rstrip("&").strip()
                if command and not command.startswith("#"):
                    found.append((path.name, command))
        script = r"(?:-m mount_env|experiments/[^\s`]+|benchmarks/[^\s`]+)"
        spans = re.findall(rf"`((?:\.venv/bin/)?python {script} [^`]+)`", text)
        found += [(path.name, span.replace("\n", " ")) for span in spans]
    return found


def test_the_manual_shows_commands():
    pages = {name for name, _ in _commands()}
    assert {"getting-started.md", "benchmarks.md", "problems.md"} <= pages


def _unique_commands() -> list[tuple[str, str]]:
    """:func:`_commands` with a command that several pages show kept once (its first page)."""
    return list({command: (name, command) for name, command in reversed(_commands())}.values())[
        ::-1
    ]


SCRIPT_MODES = ("--verify", "--table", "--scheduler", "--polish-only", "--env", "--problem")
"""The flags that choose what a script does; a command's mode is its script and the first of
these it gives (none: the script's default run)."""

WORKERS_1 = ["--workers", "1", "--no-progress"]
"""One process instead of one per core: every script gives the same results for any number
of workers (tests/test_suite_compare.py checks serial = pool = Dask bit for bit), and a pool
would start an interpreter per core."""

SHRINK: dict[str, list[str]] = {
    # the suite: the committed one is 6 problems x 16 configurations x 5 seeds at 20 x dim;
    # one problem, two optimisers, one seed at 1 x dim go through the same suite code (store,
    # per-problem tables, ranks, plots)
    "compare.py": [
        *("--problems", "paper", "--optimizers", "random,cmaes"),
        *("--budget-per-dim", "1", "--seeds", "1", *WORKERS_1),
    ],
    # one environment or problem: two optimisers at 20 evaluations and one seed instead of
    # every optimiser at 2000 and 5; the same run, tables and export
    "compare.py --env": [
        *("--optimizers", "random,cmaes", "--budget", "20", "--seeds", "1", *WORKERS_1),
    ],
    "compare.py --problem": ["--budget", "20", "--seeds", "1", *WORKERS_1],
    # on a Dask cluster: the suite's shrink with a fixed budget (the command gives --budget)
    "compare.py --scheduler": [
        *("--problems", "paper", "--optimizers", "random,cmaes", "--budget", "20"),
        *("--seeds", "1", "--no-progress"),
    ],
    # best-known searches: one CMA-ES start of 20 evaluations, stored as the command says, but
    # no gradient polish: from so poor an end it is a long SLSQP descent (30-90 s); the polish
    # and its certificate run in --polish-only's command, from a stored design. (--out: the
    # copy's file, since the default --out is the package data of the checkout tests import)
    "best_known.py --env": [
        *("--budget", "20", "--starts", "1", "--no-polish", *WORKERS_1),
        *("--out", "{copy}/mount_env/problems/data/best_known.json"),
    ],
    "best_known.py --problem": [
        *("--budget", "20", "--starts", "1", "--no-polish", *WORKERS_1),
        *("--out", "{copy}/mount_env/problems/data/best_known.json"),
    ],
    # the polish of the stored entries: the paper environment's only (--env selects it), with
    # no extra gradient start: 2 s where a constrained problem's polish takes 20-30 s; the
    # same polish, certificate and store
    "best_known.py --polish-only": [
        *("--env", "mount_env/EngineMount-v0", "--gradient-starts", "0", *WORKERS_1),
        *("--out", "{copy}/mount_env/problems/data/best_known.json"),
    ],
    # RL: the tiny settings of the fresh-clone test (a few training steps, one held-out engine
    # or start, the smallest budget); the same training, evaluation and report
    "amortized.py": [*TINY_AMORTIZED, "--no-progress"],
    "refinement.py": [*TINY_REFINEMENT, "--no-progress"],
    "rl_baselines.py": [*TINY_RL_BASELINES, "--no-progress"],
    # the rl-zoo3 tuning: one trial (the enqueued shipped entry) of 256 steps, scored on two
    # engines, into the copy's out/tune/; the same signal check, command, cap and report
    "tune_rl.py": [
        *("--trials", "1", "--steps", "256", "--evaluations", "1", "--episodes", "2"),
        *("--startup", "1"),
    ],
    # the calibration: one problem, 20 random designs and one CMA-ES run of each kind of 20
    # evaluations instead of 5 problems, 5000 and 2 x 3000; the same statistics and tables
    "calibrate_problems.py": [
        *("--problems", "i4-car", "--random", "20", "--budget", "20", "--seeds", "1"),
    ],
}
"""What a test appends to a long command of the manual (argparse keeps the last value of a
repeated flag, so these win over the command's own). A mode not listed runs as written."""

SHRUNK_VERIFY = {
    "compare.py --verify": "compare.py",
    "reproduce_paper.py --verify": "reproduce_paper.py",
}
"""Modes whose command reruns every committed run (a full suite: 22 minutes) with no flag to
run less. The default suite runs the same code path on a small result of the same kind instead
(:func:`_shrunk_verify`); tests marked slow run them as written."""


@pytest.fixture
def checkout(tmp_path, monkeypatch):
    """The current directory: a copy of the checkout's tracked files, where a command of the
    manual may write (out/, and results/ with --update) as in a fresh clone; the checkout's own
    committed results are checked to be untouched."""
    from test_outputs import GIT, tracked_copy

    if GIT is None or not (ROOT / ".git").exists():
        pytest.skip("needs git and a git checkout (the copy is of the tracked files)")
    copy = tracked_copy(tmp_path / "checkout")
    monkeypatch.chdir(copy)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    before = _committed_digest()
    yield copy
    assert _committed_digest() == before, "a manual command changed the checkout's results"


def _committed_digest() -> dict[str, str]:
    import hashlib

    folders = [ROOT / "results", ROOT / "mount_env" / "problems" / "data"]
    return {
        str(path): hashlib.sha256(path.read_bytes()).hexdigest()
        for folder in folders
        for path in sorted(folder.rglob("*"))
        if path.is_file()
    }


def _mode(script: str, argv: list[str]) -> str:
    return " ".join([script, *[flag for flag in SCRIPT_MODES if flag in argv][:1]])


def _script_words(command: str) -> list[str]:
    words = [PLACEHOLDERS.get(w, w) for w in shlex.split(command)]
    return [re.sub(r"tcp://HEAD:", "tcp://localhost:", w) for w in words]


def _run_script(script: str, argv: list[str]) -> tuple[int, str, str]:
    """``python experiments/SCRIPT ARGV`` in this process: the script file run as ``__main__``
    (so its own imports and ``main``), its exit code and output."""
    import contextlib
    import io

    path = Path("experiments") / script
    assert path.is_file(), f"{path} does not exist"
    out, err = io.StringIO(), io.StringIO()
    saved = sys.argv
    sys.argv = [str(path), *argv]
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                runpy.run_path(str(path), run_name="__main__")
                code = 0
            except SystemExit as stop:
                code = 0 if stop.code is None else stop.code
    finally:
        sys.argv = saved
    return code, out.getvalue(), err.getvalue()


def _runs(script: str, argv: list[str]) -> str:
    code, out, err = _run_script(script, argv)
    assert code == 0, (script, argv, err[-3000:])
    assert "Traceback" not in err, err[-3000:]
    return out


@pytest.mark.timeout(600)
@pytest.mark.parametrize("name,command", _unique_commands(), ids=[c for _, c in _unique_commands()])
def test_every_command_of_the_manual_runs(name, command, checkout, monkeypatch, capsys):
    """Each command runs end to end from a copy of the checkout: as written when it is quick,
    with :data:`SHRINK`'s flags appended when it is long (its as-written run is marked slow)."""
    words = _script_words(command)
    if words[0] == "make":
        # make test is the test command itself; make compare is compare.py --verify
        # results/suite, which reruns all 360 runs and takes no flag to run fewer (ARGS only
        # passes execution flags): its recipe is checked here, and that very command runs
        # shrunk and, marked slow, as written
        result = subprocess.run(
            ["make", "-n", *words[1:]], capture_output=True, text=True, cwd=ROOT, timeout=60
        )
        assert result.returncode == 0, result.stderr
        if words[1:] == ["compare"]:
            assert "experiments/compare.py --verify results/suite" in result.stdout
        return
    if words[:2] == ["pip", "install"]:
        _check_pip(words[2:])  # installing is make setup's work; tests/test_wheel.py installs
        return
    if words[0] == "dask":
        _check_dask(words)
        return
    assert Path(words[0]).name == "python", command
    words = words[1:]
    if words[:2] == ["-m", "rl_zoo3.train"]:
        # tests/test_rl_zoo.py trains this very line of the manual (plus -n 128 --seed 0)
        from test_rl_zoo import _readme_command

        assert _readme_command()[1:] == words
        return
    if words[:2] == ["-m", "mount_env"]:
        from mount_env import __main__ as cli

        assert cli.main(words[2:]) == 0
        shown = {"evaluate": "µm", "sensitivity": "largest effects on the value"}[words[2]]
        assert shown in capsys.readouterr().out
        return
    assert words[0].startswith("experiments/"), command
    script, argv = Path(words[0]).name, words[1:]
    _register_the_example_problem(monkeypatch)
    mode = _mode(script, argv)
    if mode in SHRUNK_VERIFY:
        _shrunk_verify(mode, argv, checkout)
        return
    if mode == "compare.py --scheduler":
        # needs a Dask cluster at HEAD: the slow test below starts one with the manual's
        # commands and runs this one there; here its settings go through compare.py's checks
        from mount_env.benchmark import comparison

        comparison.parse_args([*argv, *SHRINK[mode]])
        return
    extra = [flag.format(copy=checkout) for flag in SHRINK.get(mode, [])]
    _runs(script, [*argv, *extra])
    _check_outputs(script, [*argv, *extra])


def _check_outputs(script: str, argv: list[str]) -> None:
    """The files the run promises are there."""

    def last(flag: str, default: str) -> Path:
        values = [argv[i + 1] for i, word in enumerate(argv[:-1]) if word == flag]
        return Path(values[-1] if values else default)

    if "--verify" in argv:
        return
    if script == "compare.py":
        suite = not {"--env", "--problem"} & set(argv)
        out = last("--out", "out/suite" if suite else "out/compare")
        assert (out / "results.md").is_file() and (out / "runs.jsonl").is_file()
        if "--export" in argv:
            folder = Path(argv[argv.index("--export") + 2])
            assert any(folder.rglob("*.json")), f"no IOH export in {folder}"
    elif script == "best_known.py":
        assert last("--out", "").is_file()
    elif script in ("amortized.py", "refinement.py"):
        out = last("--out", f"out/{script.removesuffix('.py')}")
        assert (out / "results.json").is_file() and (out / "results.md").is_file()
    elif script == "calibrate_problems.py":
        out = last("--out", "out/problems")
        assert (out / "calibration.json").is_file() and (out / "calibration.md").is_file()
    elif script == "plot_engines.py":
        out = last("--out", "out/engines")
        assert (out / "i4-car-pressure.png").is_file() and (out / "i4-car-spectrum.png").is_file()


def _shrunk_verify(mode: str, argv: list[str], copy: Path) -> None:
    """``--verify DIR`` on a small result of DIR's kind: the committed DIR's own settings are
    read, a run of them shrunk by :data:`SHRINK` makes the small result, and the command's
    verify then reruns and checks that one."""
    script = SHRUNK_VERIFY[mode]
    committed = Path(argv[argv.index("--verify") + 1])
    small = copy / "out" / "docs" / committed.name
    if script == "compare.py":
        from mount_env.benchmark import verify as checks

        settings = checks.read_committed(committed)  # DIR is a compare.py result
        shrink = SHRINK["compare.py" if settings.suite else "compare.py --env"]
        _runs(script, [*settings.argv(), *shrink, "--out", str(small)])
    else:
        # Even a tiny reproduction costs 30 s, twice here (its report simulates the Table 4
        # designs' transient and redraws every figure), and tests/test_reproduce_paper.py makes
        # one: here DIR is checked to be a reproduction whose settings --verify reads; the
        # slow test below runs the command as written (1.5 min).
        from mount_env.benchmark import paper

        settings = paper.parse_args(argv)
        md = (settings.committed / "paper.md").read_text(encoding="utf-8")
        assert paper._HEADER.search(md), f"{committed}/paper.md: no settings line"
        return
    rest = [word for word in argv if word not in ("--verify", str(committed))]
    out = _runs(script, ["--verify", str(small), *rest, *WORKERS_1])
    assert "Mode: **exact**" in out, out  # made here: the same versions and platform


def _long(mode: str) -> list[tuple[str, str]]:
    return [
        (name, command)
        for name, command in _unique_commands()
        if command.startswith("python experiments/")
        and _mode(Path(shlex.split(command)[1]).name, shlex.split(command)[2:]) == mode
    ]


@pytest.mark.slow  # measured on 2 busy cores: results/compare 16 min, results/paper 1.5 min
@pytest.mark.timeout(7200)
@pytest.mark.parametrize(
    "name,command",
    [c for mode in SHRUNK_VERIFY for c in _long(mode)],
    ids=[c for mode in SHRUNK_VERIFY for _, c in _long(mode)],
)
def test_every_verify_command_of_the_manual_runs_as_written(name, command, checkout):
    """The commands that rerun committed results, exactly as the manual writes them: exit 0,
    the rerun agrees. (The other long commands, a suite or best-known search or an RL training
    as written, take hours: their committed results are those runs, with their provenance.)"""
    words = _script_words(command)
    out = _runs(Path(words[1]).name, words[2:])
    assert "DIFFERS" not in out, out


@pytest.mark.slow  # a Dask scheduler and 4 worker processes: 51 s on 2 busy cores
@pytest.mark.timeout(600)
def test_the_dask_commands_of_the_manual_run_a_comparison(checkout, tmp_path):
    """The manual's three Dask lines on this machine (HEAD = localhost, a free port instead of
    8786): the scheduler and the workers as written, compare.py with :data:`SHRINK`'s flags."""
    import shutil
    import socket

    if importlib.util.find_spec("distributed") is None:
        pytest.skip("Dask's distributed is not installed")
    lines = [c for name, c in _unique_commands() if name == "benchmarks.md" and "8786" in c]
    assert [line.split()[:2] for line in lines] == [
        ["dask", "scheduler"],
        ["dask", "worker"],
        ["python", "experiments/compare.py"],
    ]
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = str(probe.getsockname()[1])
    scheduler_words, worker_words, compare_words = (
        [w.replace("8786", port) for w in _script_words(line)] for line in lines
    )
    dask = shutil.which("dask", path=os.path.dirname(sys.executable)) or shutil.which("dask")
    assert dask is not None, "the dask command line is not installed"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    started = [
        subprocess.Popen(
            [dask, *words[1:]],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
            cwd=tmp_path,
        )
        for words in (scheduler_words, worker_words)
    ]
    try:
        _wait_for_port(int(port))  # compare.py refuses a scheduler that is not up yet
        argv = [*compare_words[2:], *SHRINK["compare.py --scheduler"], "--worker-timeout", "120"]
        _runs("compare.py", argv)
    finally:
        for process in reversed(started):
            process.terminate()
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
    assert (checkout / "out" / "suite" / "results.md").is_file()


def _wait_for_port(port: int, seconds: float = 60.0) -> None:
    import socket
    import time

    end = time.monotonic() + seconds
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.2)


def _check_dask(words: list[str]) -> None:
    """The Dask commands' own flags are the CLI's (tests/test_suite_compare.py runs a suite on
    a Dask cluster; the slow test below runs these commands)."""
    assert words[1] in ("scheduler", "worker"), words
    if importlib.util.find_spec("distributed") is None:
        pytest.skip("Dask's distributed is not installed")


def _check_pip(args: list[str]) -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    lock = (ROOT / "requirements.lock").read_text(encoding="utf-8")
    for arg in (a for a in args if not a.startswith("-")):
        if arg.startswith("torch=="):
            assert f"\n{arg}\n" in lock, f"{arg} is not the lock's torch"
        elif arg.startswith("http"):
            continue  # the index URL of --index-url
        elif "[" in arg:
            name, extras = arg.split("[", 1)
            assert name in (".", "mount-env") or (ROOT / name).is_dir(), arg
            for extra in extras.rstrip("]").split(","):
                assert extra in project["optional-dependencies"], f"no extra {extra!r}"
        else:
            assert (ROOT / arg).exists(), f"pip install {arg}: no such path"


def _register_the_example_problem(monkeypatch) -> None:
    """What installing examples/third_party_problem does: ``paper-slow`` becomes a problem.

    Only for this test: the registry is restored afterwards, so that no other test on the same
    worker sees a problem that the package does not ship.
    """
    from mount_env import problems
    from mount_env.problems import registry

    monkeypatch.setattr(registry, "_FACTORIES", dict(registry._FACTORIES))
    monkeypatch.setattr(registry, "_BUILT", dict(registry._BUILT))
    if "paper-slow" in problems.names():
        return
    path = ROOT / "examples" / "third_party_problem" / "src" / "tiny_mount_problem" / "__init__.py"
    problems.register(runpy.run_path(str(path))["make_problem"]())


# --- the README ---------------------------------------------------------------------------------


def test_the_readme_is_a_front_page():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(readme.splitlines()) <= 300
    contents = readme.split("## Contents", 1)[1].split("\n## ", 1)[0]
    headings = {
        re.sub(r"[^\w\- ]", "", h).strip().lower().replace(" ", "-")
        for h in re.findall(r"^## (.+)$", readme, flags=re.MULTILINE)
    }
    anchors = re.findall(r"\]\(#([\w-]+)\)", contents)
    assert anchors and set(anchors) <= headings, set(anchors) - headings
    for page_ in PAGES:
        if page_.name != "index.md":
            assert f"](docs/{page_.name})" in readme, f"the README does not link {page_.name}"


def test_every_relative_link_of_the_readme_and_the_manual_exists():
    for path in [ROOT / "README.md", *PAGES]:
        text = re.sub(r"```.*?```", "", path.read_text(encoding="utf-8"), flags=re.DOTALL)
        for url in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"^[a-z]+:|^#", url):
                continue
            target = (path.parent / url.split("#", 1)[0]).resolve()
            assert target.exists(), f"{path.relative_to(ROOT)} links to {url}, which is missing"


def test_the_benchmarks_page_shows_the_committed_ranking():
    results = ROOT / "results" / "suite" / "results.md"
    if not results.is_file():
        pytest.skip("results/suite has not been generated (make compare)")
    text = results.read_text(encoding="utf-8")
    start = text.index("| optimiser | mean rank |")
    ranking = text[start : text.index("\n", text.index("Friedman", start))]
    assert ranking in page("benchmarks.md"), "docs/benchmarks.md's ranking differs from results/"


def test_car_space_is_public_and_its_example_runs():
    """Issue 22: the car design space was only in the source; a new car problem reuses it."""
    import doctest

    from mount_env import problems
    from mount_env.problems import car_space

    assert "car_space" in problems.__all__
    finder = doctest.DocTestFinder()
    (test,) = finder.find(car_space, "car_space", globs={})
    assert test.examples, "car_space's docstring has an example"
    result = doctest.DocTestRunner().run(test)
    assert result.failed == 0 and result.attempted >= 3


def test_the_stated_number_of_suite_runs_is_the_committed_suite_s():
    import csv

    with open(ROOT / "results" / "suite" / "results.csv", encoding="utf-8") as handle:
        runs = sum(int(row["runs"]) for row in csv.DictReader(handle))
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    benchmarks = page("benchmarks.md")
    assert f"`make compare` reruns all {runs}\n" in readme or f"reruns all {runs} " in readme
    assert f"): {runs} runs in one resumable store" in " ".join(benchmarks.split())

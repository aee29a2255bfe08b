"""The manual under docs/ (issue 22, item 2): it builds warning-free, every page is in its
navigation, every Python block of every page runs, and every command it shows is one that works.

Commands: a shell command of the manual (a ``sh``/``bash`` block or an inline ``python ...``
span) is run through its own script's argument parser and settings checks, exactly as written
(long runs are not started: the flags and values are what goes stale); ``python -m mount_env``
runs for real; ``make`` targets run as ``make -n``; ``pip install`` names a path or an extra that
exists; rl-zoo3's command is trained by tests/test_rl_zoo.py and the Dask commands need Dask.
"""

from __future__ import annotations

import argparse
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


@pytest.mark.parametrize("name,command", _commands(), ids=[c for _, c in _commands()])
def test_every_command_of_the_manual_works_as_written(name, command, monkeypatch, capsys):
    words = shlex.split(command)
    if words[0] == "make":
        result = subprocess.run(
            ["make", "-n", *words[1:]], capture_output=True, text=True, cwd=ROOT, timeout=60
        )
        assert result.returncode == 0, result.stderr
        return
    if words[:2] == ["pip", "install"]:
        _check_pip(words[2:])
        return
    if words[0] == "dask":
        assert words[1] in ("scheduler", "worker")
        if importlib.util.find_spec("distributed") is None:
            pytest.skip("Dask's distributed is not installed")
        return
    assert Path(words[0]).name == "python", command
    words = [PLACEHOLDERS.get(w, w) for w in words[1:]]
    words = [re.sub(r"tcp://HEAD:", "tcp://localhost:", w) for w in words]
    if words[:2] == ["-m", "rl_zoo3.train"]:  # trained for real in tests/test_rl_zoo.py
        assert importlib.util.find_spec("rl_zoo3") is not None
        return
    if words[:2] == ["-m", "mount_env"]:
        from mount_env import __main__ as cli

        assert cli.main(words[2:]) == 0
        shown = {"evaluate": "µm", "sensitivity": "largest effects on the value"}[words[2]]
        assert shown in capsys.readouterr().out
        return
    _parse_as_the_script_does(ROOT / words[0], words[1:], monkeypatch)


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


class _Parsed(BaseException):
    """Raised instead of running the script, once its parser accepted the flags."""


PARSE_ARGS = {
    "compare.py": "mount_env.benchmark.comparison",
    "best_known.py": "mount_env.benchmark.best_known",
    "reproduce_paper.py": "mount_env.benchmark.paper",
    "amortized.py": "mount_env.benchmark.amortized",
    "refinement.py": "mount_env.benchmark.refinement",
}
"""The scripts whose settings checks (problem names, optimiser options, output rules) sit in a
``parse_args`` of their module: the command goes through it whole."""


def _parse_as_the_script_does(script: Path, argv: list[str], monkeypatch) -> None:
    assert script.is_file(), f"{script.relative_to(ROOT)} does not exist"
    _register_the_example_problem(monkeypatch)
    if script.name in ("amortized.py", "refinement.py") and "--verify" in argv:
        # --verify [--out DIR] reads every setting from DIR/results.json (verify_main)
        rest = [a for a in argv if a != "--verify"]
        assert rest == [] or (rest[0] == "--out" and len(rest) == 2), argv
        folder = ROOT / (rest[1] if rest else "out/none")
        assert not rest or (folder / "results.json").is_file(), f"{folder}: no results.json"
        return
    if script.name in PARSE_ARGS:
        module = importlib.import_module(PARSE_ARGS[script.name])
        module.parse_args(argv)  # raises ValueError (or exits 2) on a stale flag or value
        return
    original = argparse.ArgumentParser.parse_args

    def parse_only(self, args=None, namespace=None):
        original(self, args, namespace)
        raise _Parsed

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse_only)
    monkeypatch.setattr(sys, "argv", [str(script), *argv])
    with pytest.raises(_Parsed):
        runpy.run_path(str(script), run_name="__main__")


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

"""Every command line explains itself (issue 22, item 3): each flag of every script has help text
and shows its default, the help names only commands and modules that exist, and the usage line is
the command as the user typed it."""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import re
import runpy
import subprocess
import sys
from pathlib import Path

import pytest

from mount_env import __main__ as cli

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted([*(ROOT / "experiments").glob("*.py"), *(ROOT / "benchmarks").glob("bench_*.py")])
"""Every script a user runs; ``python -m mount_env`` is checked beside them."""


def _help_of(script: Path | None, argv: list[str], monkeypatch, capsys):
    """Run ``script --help`` (``python -m mount_env`` when None) in this process: the parsers
    it built and the text it printed."""
    parsers: list[argparse.ArgumentParser] = []
    original = argparse.ArgumentParser.parse_args

    def recording(self, args=None, namespace=None):
        parsers.append(self)
        return original(self, args, namespace)

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", recording)
    monkeypatch.setattr(sys, "argv", [str(script or "python -m mount_env"), *argv])
    with pytest.raises(SystemExit) as stop:
        if script is None:
            cli.main(argv)
        else:
            runpy.run_path(str(script), run_name="__main__")
    assert stop.value.code == 0, (script, capsys.readouterr().err[-2000:])
    return parsers, capsys.readouterr().out


def _all_parsers(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    found = [parser]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                found += _all_parsers(sub)
    return found


def _undocumented(parser: argparse.ArgumentParser) -> list[str]:
    """The flags of ``parser`` without help text, or whose formatted help hides its default."""
    formatter = parser._get_formatter()
    missing = []
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        name = "/".join(action.option_strings) or action.dest
        text = formatter._expand_help(action) if action.help else ""
        if not text.strip():
            missing.append(f"{name}: no help")
        elif action.option_strings and action.nargs != 0 and "default" not in text.lower():
            missing.append(f"{name}: no default shown ({text!r})")
    return missing


def _named_commands(text: str) -> list[str]:
    """Every ``python -m MODULE [SUBCOMMAND]`` and ``experiments/x.py`` a help text names."""
    text = re.sub(r"\s+", " ", text)
    return re.findall(r"python -m [\w.]+(?: [a-z][\w-]*)?", text) + re.findall(
        r"\b(?:experiments|benchmarks)/\w+\.py", text
    )


def _check_named(command: str) -> str | None:
    """None when ``command`` exists, else what is wrong with it."""
    if command.startswith("python -m "):
        words = command.split()
        module = words[2]
        if importlib.util.find_spec(module) is None:
            return f"{command}: no module {module}"
        if module == "mount_env" and len(words) > 3:
            parser = argparse.ArgumentParser()
            subcommands = set()
            for parser in _all_parsers(_mount_env_parser()):
                for action in parser._actions:
                    if isinstance(action, argparse._SubParsersAction):
                        subcommands |= set(action.choices)
            if words[3] not in subcommands:
                return f"{command}: python -m mount_env has no command {words[3]!r}"
        return None
    return None if (ROOT / command).is_file() else f"{command}: no such script"


def _mount_env_parser() -> argparse.ArgumentParser:
    captured: list[argparse.ArgumentParser] = []
    original = argparse.ArgumentParser.parse_args

    def stop(self, args=None, namespace=None):
        captured.append(self)
        raise SystemExit(0)

    argparse.ArgumentParser.parse_args = stop
    try:
        with pytest.raises(SystemExit):
            cli.main(["evaluate", "paper-run-1"])
    finally:
        argparse.ArgumentParser.parse_args = original
    return captured[0]


def _dotted_names(text: str) -> list[str]:
    """``mount_env.x.y`` / ``optimizers.x`` references a help text makes."""
    text = re.sub(r"\s+", " ", text)
    return sorted(set(re.findall(r"\b(?:mount_env|optimizers)(?:\.\w+)+", text)))


def _resolves(dotted: str) -> bool:
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            target = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        try:
            for attribute in parts[cut:]:
                target = getattr(target, attribute)
        except AttributeError:
            return False
        return True
    return False


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_flag_of_every_script_has_help_showing_its_default(script, monkeypatch, capsys):
    parsers, text = _help_of(script, ["--help"], monkeypatch, capsys)
    assert parsers, f"{script.name} --help built no parser"
    assert not _undocumented(parsers[-1]), _undocumented(parsers[-1])
    wrong = [m for c in _named_commands(text) if (m := _check_named(c))]
    wrong += [f"{name} does not exist" for name in _dotted_names(text) if not _resolves(name)]
    assert not wrong, wrong


def test_the_mount_env_command_line_has_help_showing_its_defaults(monkeypatch, capsys):
    for argv in (["--help"], ["evaluate", "--help"]):
        parsers, text = _help_of(None, argv, monkeypatch, capsys)
        for parser in _all_parsers(parsers[0]):
            assert not _undocumented(parser), _undocumented(parser)
        assert "(default: paper)" in text or argv == ["--help"]


def test_the_help_check_catches_a_command_that_does_not_exist():
    """The stale `python -m mount_env problems` of best_known.py's help (issue 22) is refused."""
    assert _check_named("python -m mount_env problems")
    assert _check_named("python -m mount_env evaluate") is None
    assert _check_named("experiments/nowhere.py")
    assert not _resolves("mount_env.benchmark.best_known.NO_SUCH_THING")
    assert _resolves("mount_env.benchmark.best_known.BUDGETS")


@pytest.mark.parametrize("name", ["calibrate_problems.py", "plot_engines.py"])
def test_a_docstring_list_keeps_its_line_breaks(name, monkeypatch, capsys):
    script = ROOT / "experiments" / name
    _, text = _help_of(script, ["--help"], monkeypatch, capsys)
    doc = runpy.run_path(str(script))["__doc__"]
    usage = next(line for line in doc.splitlines() if line.startswith("    python "))
    assert usage in text.splitlines(), "the docstring's usage line was reflowed"
    bullets = [line for line in doc.splitlines() if line.startswith("- ")]
    assert all(line in text.splitlines() for line in bullets)


def test_the_default_optimiser_list_in_compare_help_is_what_it_runs(monkeypatch, capsys):
    """On a problem the default is every usable optimiser, the RL ones included (issue 22)."""
    import optimizers
    from mount_env.benchmark import comparison

    settings = comparison.parse_args(["--problem", "paper", "--budget", "40"])
    kinds = {optimizers.available()[label.split("(")[0]].kind for label in settings.optimizers}
    usable = set(optimizers.available().usable())
    assert {label.split("(")[0] for label in settings.optimizers} == usable
    _, text = _help_of(ROOT / "experiments" / "compare.py", ["--help"], monkeypatch, capsys)
    text = re.sub(r"\s+", " ", text)
    if "rl" in kinds:
        assert "non-RL" not in text and "RL ones included" in text


def test_the_usage_line_names_the_command_as_typed():
    assert cli.program_name("/venv/bin/mount-env") == "mount-env"
    assert cli.program_name("/src/mount_env/__main__.py") == "python -m mount_env"
    script = Path(sys.executable).with_name("mount-env")
    if not script.is_file():
        pytest.skip("the mount-env console script is not installed in this venv")
    result = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("usage: mount-env "), result.stdout[:200]


def test_the_progress_bar_is_off_when_stderr_is_not_a_terminal(tmp_path, capsys):
    """tqdm's ``disable=None``: a log file gets no bar even without ``--no-progress``."""
    import mount_env
    from mount_env.benchmark.jobs import JobSpec, execute
    from mount_env.benchmark.store import RunStore

    specs = [JobSpec("random", 0, 8, "", mount_env.__version__, problem="paper")]
    execute(specs, RunStore(tmp_path / "runs.jsonl"), workers=1, progress=True)
    assert not sys.stderr.isatty()
    err = capsys.readouterr().err
    assert "it/s" not in err and "|" not in err, err[-500:]


def test_make_compare_passes_flags_through():
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    recipe = makefile.split("\ncompare:", 1)[1].split("\n\n", 1)[0]
    assert "experiments/compare.py --verify results/suite $(ARGS)" in recipe

"""Every writer of a committed result states how it was made: the command, the commit, the
versions of every package that can change a number and the platform (issue 19)."""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import shlex
from pathlib import Path

from provenance_check import assert_record, assert_section

from mount_env.benchmark import comparison, provenance
from mount_env.benchmark.jobs import invoked_as, result_provenance

ROOT = Path(__file__).resolve().parents[1]
ENV = "mount_env/EngineMount-v0"


def _quiet(fn, *args):
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        return fn(*args)


def test_the_command_is_the_script_and_its_flags_and_is_reset_afterwards():
    outside = result_provenance()["command"]
    assert outside == provenance.command_line()  # not started through a script's main
    flags = ["--out", "a folder/with space", "--seeds", "2"]
    with invoked_as("experiments/compare.py", flags) as command:
        assert command == "python experiments/compare.py " + shlex.join(flags)
        assert shlex.split(command)[2:] == flags  # retypable, quoting included
        assert result_provenance()["command"] == command
        with invoked_as("experiments/best_known.py", []):
            assert result_provenance()["command"] == "python experiments/best_known.py"
        assert result_provenance()["command"] == command
    assert result_provenance()["command"] == outside
    with invoked_as("experiments/compare.py", None) as command:  # started from a shell
        assert command == provenance.command_line()


def test_a_one_target_comparison_states_its_provenance(tmp_path):
    out = tmp_path / "cmp"
    argv = ["--env", ENV, "--optimizers", "random", "--budget", "30", "--seeds", "1"]
    argv += ["--workers", "1", "--no-progress", "--out", str(out)]
    assert _quiet(comparison.main, argv) == 0
    command = "python experiments/compare.py " + shlex.join(argv)
    text = (out / "results.md").read_text(encoding="utf-8")
    assert_section(text, command)
    assert_record(json.loads((out / "provenance.json").read_text(encoding="utf-8")), command)
    assert "wall time /" not in text  # wall-clock figures stay in the uncommitted timings


def _calibrate_module():
    spec = importlib.util.spec_from_file_location(
        "calibrate_problems", ROOT / "experiments" / "calibrate_problems.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_calibration_states_the_provenance_of_each_record(tmp_path):
    calibrate = _calibrate_module()
    argv = ["--problems", "i4-car", "--random", "40", "--budget", "40", "--seeds", "1"]
    argv += ["--out", str(tmp_path)]
    assert _quiet(calibrate.main, argv) == 0
    command = "python experiments/calibrate_problems.py " + shlex.join(argv)
    records = json.loads((tmp_path / "calibration.json").read_text(encoding="utf-8"))
    assert_record(records["i4-car"]["provenance"], command)
    assert_section((tmp_path / "calibration.md").read_text(encoding="utf-8"), command)


def test_calibration_records_of_other_runs_keep_their_own_provenance():
    calibrate = _calibrate_module()
    here = provenance.collect("python experiments/calibrate_problems.py --problems i4-car")
    older = dict(here, command="python experiments/calibrate_problems.py", commit="0" * 40)

    def record(name: str, prov: dict | None) -> dict:
        runs = {"budget": 1, "runs": [{"seed": 0, "feasible_found": False, "value": 1.0}]}
        return {
            "problem": name,
            "dim": 1,
            "scenarios": 1,
            "unit": "N",
            "random": {"median_value": 1.0, "feasible_share": 0.0, "constraints": {}},
            "constrained_cmaes": runs,
            "unconstrained_cmaes": {"budget": 1, "runs": [{"value": 1.0, "violated": []}]},
            **({} if prov is None else {"provenance": prov}),
        }

    one = calibrate.markdown([record("a", here), record("b", here)])
    assert_section(one, here["command"])
    two = calibrate.markdown([record("a", older), record("b", here), record("c", None)])
    assert two.count("## Provenance") == 3
    assert "Problems `a`:" in two and "Problems `b`:" in two and "not recorded" in two
    assert f"`{older['commit']}`" in two and f"`{here['command']}`" in two

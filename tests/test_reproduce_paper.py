"""mount_env.benchmark.paper (experiments/reproduce_paper.py) on a tiny budget: every output, its
agreement with the physics and the store, resumability (rerun, SIGKILL) and the command-line
errors."""

from __future__ import annotations

import contextlib
import io
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from provenance_check import assert_section

from mount_env import PAPER_DESIGNS, PAPER_ENGINE, mount_peaks, peak_displacement
from mount_env.benchmark import paper
from mount_env.excitation import force_harmonics

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "experiments" / "reproduce_paper.py"
TINY = ["--budget", "60", "--seeds", "1", "--runs", "2", "--workers", "1", "--no-progress"]
N_RECORDS = 2 * (16 * 1 + 1)
"""Two variants × (16 cells × 1 seed + the second of the two runs at P_c = 0.8, P_m = 0.05)."""


def _main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = paper.main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("paper")
    argv = [*TINY, "--out", str(out)]
    code, stdout, stderr = _main(argv)
    assert code == 0, stderr
    return {"out": out, "stdout": stdout, "stderr": stderr, "argv": argv}


def _records(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]


def _table_after(markdown: str, heading_start: str) -> list[list[str]]:
    """Body rows of the first Markdown table after the heading that starts with heading_start."""
    lines = markdown.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(heading_start))
    first = next(i for i in range(start, len(lines)) if lines[i].startswith("|"))
    rows = []
    for line in lines[first + 2 :]:
        if not line.startswith("|"):
            break
        rows.append([cell.strip().strip("*") for cell in line.strip("|").split("|")])
    return rows


def test_every_output_exists_and_the_headline_is_printed(tiny):
    out = tiny["out"]
    names = ["runs.jsonl", "paper.md"]
    for variant in ("aca", "aca-sym"):
        names += [
            f"fig{n}_pc{p_c}_{variant}.png" for n, p_c in zip(range(6, 10), paper.P_C, strict=True)
        ]
        names.append(f"fig10_pc0.8_pm0.05_{variant}.png")
    for name in names:
        assert (out / name).stat().st_size > 0, name
    markdown = (out / "paper.md").read_text()
    for name in names[2:]:
        assert f"]({name})" in markdown
    assert_section(markdown, "python experiments/reproduce_paper.py " + shlex.join(tiny["argv"]))
    assert "| paper, Table 4 (its own model) | 81.45–81.67 |" in tiny["stdout"]
    assert f"{N_RECORDS} run(s) executed, 0 skipped" in tiny["stderr"]
    assert not list(out.glob(".*tmp*")), "no temporary files are left behind"


def test_table_4_designs_are_reported_with_the_models_d(tiny):
    rows = _table_after((tiny["out"] / "paper.md").read_text(), "## 1.")
    assert [row[0] for row in rows] == list(PAPER_DESIGNS)
    for row in rows:
        design = PAPER_DESIGNS[row[0]]
        assert row[1:4] == [f"{v * 1e6:.2f}" for v in mount_peaks(design)]
        assert row[4] == f"{peak_displacement(design) * 1e6:.2f}"
    low = min(peak_displacement(d) for d in PAPER_DESIGNS.values()) * 1e6
    assert f"| Table 4 designs under this model (docs/model.md) | {low:.2f}–" in tiny["stdout"]


def test_the_sweep_holds_16_cells_for_each_variant(tiny):
    records = _records(tiny["out"])
    assert len(records) == N_RECORDS == len({r["key"] for r in records})
    for variant in ("aca", "aca-sym"):
        mine = [r for r in records if r["optimizer"] == variant]
        cells = {(r["options"]["p_c"], r["options"]["p_m"]) for r in mine}
        assert cells == {(p_c, p_m) for p_c in paper.P_C for p_m in paper.P_M}
        assert sorted(r["seed"] for r in mine if r["options"] == {"p_c": 0.8, "p_m": 0.05}) == [
            0,
            1,
        ]
        for record in mine:
            assert record["evaluations"] == 60 and record["env_id"] == paper.ENV_ID
            assert record["resolved_options"]["p_c"] == record["options"]["p_c"]


def test_the_repeated_runs_table_matches_the_store_and_the_physics(tiny):
    markdown = (tiny["out"] / "paper.md").read_text()
    records = _records(tiny["out"])
    for variant in ("aca", "aca-sym"):
        runs = sorted(
            (
                r
                for r in records
                if r["optimizer"] == variant and r["options"] == {"p_c": 0.8, "p_m": 0.05}
            ),
            key=lambda r: r["seed"],
        )
        heading = next(
            line
            for line in markdown.splitlines()
            if line.startswith("## ") and f"Repeated runs of `{variant}`" in line
        )
        table = {row[0]: row[1:] for row in _table_after(markdown, heading)}
        for i, record in enumerate(runs):
            design = np.array(record["best_design"])
            assert peak_displacement(design) * 1e6 == pytest.approx(record["best_value"], rel=1e-9)
            assert table["D (µm)"][i] == f"{record['best_value']:.2f}"
            assert table["x1 (cm)"][i] == f"{design[0] * 100:.1f}"
            assert table["theta_z3 (°)"][i] == f"{design[17]:.1f}"
            assert table["alpha4 (°)"][i] == f"{design[21]:.1f}"


@pytest.mark.slow  # it redraws every figure; make test reruns a suite and a comparison for nothing
def test_a_rerun_executes_nothing_and_keeps_the_store(tiny):
    store = tiny["out"] / "runs.jsonl"
    before = store.read_bytes()
    code, _, stderr = _main([*TINY, "--out", str(tiny["out"])])
    assert code == 0
    assert f"0 run(s) executed, {N_RECORDS} skipped" in stderr
    assert store.read_bytes() == before


def test_the_floor_uses_the_engines_second_order_force():
    floor = paper.mass_control_floor(samples=64)
    second_order_x = abs(force_harmonics(np.zeros(4), PAPER_ENGINE)[1, 0])
    assert floor["force_n"] == pytest.approx(second_order_x, rel=1e-12)
    w = PAPER_ENGINE.speed_rad_s
    assert floor["floor_um"] == pytest.approx(second_order_x / (250.0 * 4 * w**2) * 1e6)
    assert floor["random_top_mode_hz"] < floor["order_2_hz"] / 2


@pytest.mark.slow  # three tiny runs; make test kills a suite run (tests/test_suite_compare.py)
def test_sigkill_loses_no_finished_run_and_fresh_starts_over(tmp_path):
    out = tmp_path / "killed"
    process = subprocess.Popen(
        [sys.executable, str(SCRIPT), *TINY, "--out", str(out)],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    store = out / "runs.jsonl"
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and process.poll() is None:
        if store.exists() and store.read_bytes().count(b"\n") >= 3:
            break
        time.sleep(0.02)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    kept = [line for line in store.read_bytes().split(b"\n")[:-1]]
    finished = {json.loads(line)["key"] for line in kept}
    assert 3 <= len(finished) < N_RECORDS, "the kill lands in the middle of the runs"
    code, _, stderr = _main([*TINY, "--out", str(out)])
    assert code == 0
    assert f"{N_RECORDS - len(finished)} run(s) executed, {len(finished)} skipped" in stderr
    assert len({r["key"] for r in _records(out)}) == len(_records(out)) == N_RECORDS
    # --fresh starts over.
    code, _, stderr = _main([*TINY, "--out", str(out), "--fresh"])
    assert code == 0 and f"{N_RECORDS} run(s) executed, 0 skipped" in stderr
    assert len(_records(out)) == N_RECORDS


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--budget", "0"], "--budget must be an integer >= 1, got 0"),
        (["--seeds", "-1"], "--seeds must be an integer >= 1, got -1"),
        (["--runs", "0"], "--runs must be an integer >= 1, got 0"),
        (["--workers", "0"], "--workers must be an integer >= 1, got 0"),
    ],
)
def test_bad_values_exit_2_naming_the_flag(tmp_path, flags, message):
    code, _, stderr = _main([*flags, "--out", str(tmp_path)])
    assert code == 2
    assert stderr.startswith("error: ") and message in stderr
    assert not (tmp_path / "runs.jsonl").exists()


def test_command_line_exits_2_and_documents_every_flag(tmp_path):
    result = subprocess.run(
        [sys.executable, str(SCRIPT), "--budget", "lots", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert result.returncode == 2
    assert "--budget" in result.stderr and "'lots'" in result.stderr
    help_text = subprocess.run(
        [sys.executable, str(SCRIPT), "--help"], capture_output=True, text=True, cwd=ROOT
    ).stdout
    for flag in (
        "--budget",
        "--seeds",
        "--runs",
        "--out",
        "--workers",
        "--scheduler",
        "--connect-timeout",
        "--worker-timeout",
        "--fresh",
        "--no-progress",
    ):
        assert flag in help_text

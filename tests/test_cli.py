import json
import subprocess
import sys

import numpy as np
import pytest

from mount_env import PAPER_DESIGNS, PAPER_SPACE, natural_frequencies, peak_displacement
from mount_env.__main__ import main


def test_evaluate_preset_prints_peaks_d_and_frequencies(capsys):
    assert main(["evaluate", "paper-run-3"]) == 0
    out = capsys.readouterr().out
    design = PAPER_DESIGNS["paper-run-3"]
    assert f"{peak_displacement(design) * 1e6:10.3f} µm" in out
    assert out.count("mount ") == 3
    assert f"{natural_frequencies(design)[-1]:.3f}" in out


@pytest.mark.parametrize("form", ["json-list", "json-dict", "csv-row", "csv-header"])
def test_evaluate_design_files(tmp_path, capsys, form):
    design = PAPER_SPACE.sample(5)
    if form == "json-list":
        path = tmp_path / "d.json"
        path.write_text(json.dumps(design.tolist()))
    elif form == "json-dict":
        path = tmp_path / "d.json"
        path.write_text(json.dumps(dict(zip(PAPER_SPACE.names, design.tolist(), strict=True))))
    elif form == "csv-row":
        path = tmp_path / "d.csv"
        path.write_text(",".join(str(float(v)) for v in design) + "\n")
    else:
        path = tmp_path / "d.csv"
        path.write_text(
            ",".join(PAPER_SPACE.names) + "\n" + ",".join(str(float(v)) for v in design) + "\n"
        )
    assert main(["evaluate", str(path)]) == 0
    assert f"{peak_displacement(design) * 1e6:10.3f} µm" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("content", "suffix", "message"),
    [
        ("[1, 2, 3]", ".json", "22 values"),
        ('{"x1": 0.3}', ".json", "missing"),
        ("{oops", ".json", "not valid JSON"),
        ("a,b\n1,2\n3,4\n", ".csv", "one row"),
        ("1,2", ".txt", ".json or .csv"),
    ],
)
def test_bad_design_files_exit_2_with_a_message(tmp_path, capsys, content, suffix, message):
    path = tmp_path / f"d{suffix}"
    path.write_text(content)
    assert main(["evaluate", str(path)]) == 2
    assert message in capsys.readouterr().err


def test_module_entry_point_runs_and_unknown_preset_exits_2():
    ok = subprocess.run(
        [sys.executable, "-m", "mount_env", "evaluate", "paper-run-1"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert ok.returncode == 0 and "peak displacement D" in ok.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "mount_env", "evaluate", "paper-run-9"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert bad.returncode == 2 and "paper-run-1" in bad.stderr
    assert np.isfinite(peak_displacement(PAPER_DESIGNS["paper-run-1"]))

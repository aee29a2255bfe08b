"""The wheel, installed as a user installs it, is whole: best knowns, hyperparameters, examples.

The source tree hides what a wheel lacks (a file read from beside the package is there in a
checkout and nowhere in site-packages), so this builds the wheel from the package's own files,
installs it into a fresh venv and runs there, outside the checkout, with the checkout off the path.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")

# What the wheel is built from (pyproject's packages.find and readme); results/, tests/ and the
# scripts are not part of the package, so a file read from them is missing here as for a user.
SOURCES = ("pyproject.toml", "README.md", "mount_env", "optimizers")
PIP = (sys.executable, "-m", "pip")

CHECK = textwrap.dedent(
    """
    import json, sys
    import mount_env
    from mount_env import hyperparams, problems

    rows = {}
    for name in problems.available().usable():
        best = problems.get(name).best_known
        rows[name] = None if best is None else [best.value, len(best.design), best.command]
    loaded = {algo: sorted(hyperparams.load(algo)) for algo in hyperparams.ALGORITHMS}
    files = {algo: hyperparams.path(algo).is_file() for algo in hyperparams.ALGORITHMS}
    print(json.dumps({"file": mount_env.__file__, "path": sys.path, "best_known": rows,
                      "hyperparams": loaded, "hyperparam_files": files}))
    """
)


def _quick_example() -> str:
    """The README's first two Python blocks: the model's API and the environment's."""
    blocks = re.findall(r"```python\n(.*?)```", README, flags=re.DOTALL)
    assert len(blocks) >= 2
    return "\n\n".join(blocks[:2])


def _fresh_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["PYTHONNOUSERSITE"] = "1"
    return env


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """The python of a fresh venv holding only the wheel; the outer venv's site-packages give
    the dependencies through a .pth path line (which does not run the editable finder there)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in SOURCES:
        source = ROOT / name
        if source.is_dir():
            ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
            shutil.copytree(source, src / name, ignore=ignore)
        else:
            shutil.copy2(source, src / name)
    wheels = tmp / "wheels"
    build = subprocess.run(
        [*PIP, "wheel", "--no-deps", "--no-build-isolation", "-q", str(src), "-w", str(wheels)],
        capture_output=True,
        text=True,
        timeout=240,
        env=_fresh_env(),
    )
    assert build.returncode == 0, build.stderr[-3000:]
    [wheel] = wheels.glob("mount_env-*.whl")
    fresh = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(fresh)], check=True)
    python = fresh / "bin" / "python"
    if not python.exists():  # Windows
        python = fresh / "Scripts" / "python.exe"
    install = subprocess.run(
        [*PIP, "--python", str(python), "install", "--no-deps", "-q", str(wheel)],
        capture_output=True,
        text=True,
        timeout=240,
        env=_fresh_env(),  # with the checkout on PYTHONPATH, pip would see mount-env installed
    )
    assert install.returncode == 0, install.stderr[-3000:]
    site = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
        env=_fresh_env(),
    ).stdout.strip()
    outer = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (Path(site) / "outer_dependencies.pth").write_text("\n".join(sorted(outer)) + "\n")
    return python


def _run(python: Path, code: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(python), "-c", code],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=_fresh_env(),
        timeout=240,
    )


@pytest.mark.timeout(600)
def test_every_problem_of_the_installed_wheel_has_its_best_known(installed, tmp_path):
    result = _run(installed, CHECK, tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    got = json.loads(result.stdout.strip().splitlines()[-1])
    venv = installed.parent.parent.resolve()
    # the wheel's copy, not the checkout's: otherwise the test proves nothing
    assert Path(got["file"]).resolve().is_relative_to(venv), got["file"]
    assert not any(Path(p).resolve() == ROOT for p in got["path"] if p)
    from mount_env import hyperparams, problems

    names = list(problems.available().usable())
    assert sorted(got["best_known"]) == sorted(names)
    for name in names:
        row = got["best_known"][name]
        assert row is not None, f"{name}: no best known in the installed package"
        here = problems.get(name).best_known
        assert row == [here.value, len(here.design), here.command], name
    for algo in hyperparams.ALGORITHMS:
        assert got["hyperparam_files"][algo], algo
        assert got["hyperparams"][algo] == sorted(hyperparams.load(algo)), algo


@pytest.mark.timeout(600)
def test_the_readme_quick_example_runs_from_the_installed_wheel(installed, tmp_path):
    result = _run(installed, _quick_example(), tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "reward" in result.stdout and "µm" in result.stdout

"""The README's examples run as written; the optimiser table of the manual matches the registry.

The README is the front page (issue 22); its longer examples moved to docs/, whose every block
tests/test_docs.py runs.
"""

import re
import subprocess
import sys
from pathlib import Path

import pytest

import optimizers

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
OPTIMISERS_PAGE = (ROOT / "docs" / "optimizers.md").read_text(encoding="utf-8")


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README, flags=re.DOTALL)


@pytest.mark.timeout(300)
def test_every_python_example_in_the_readme_runs():
    blocks = python_blocks()
    assert len(blocks) >= 2
    result = subprocess.run(
        [sys.executable, "-c", "\n\n".join(blocks)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=280,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "free rotations: 0" in result.stdout


def test_the_manual_optimiser_table_matches_the_registry():
    page = OPTIMISERS_PAGE
    for name, info in optimizers.available().items():
        if name == "hill-climb":  # the example plugin, when it happens to be installed
            continue
        assert f"| `{name}`" in page and info.description in page and info.kind in page


def test_quickstart_is_exactly_the_two_make_commands():
    quickstart = README.split("## Quickstart", 1)[1].split("##", 1)[0]
    commands = re.findall(r"```sh\n(.*?)```", quickstart, flags=re.DOTALL)[0].strip().splitlines()
    assert [line.split("#")[0].strip() for line in commands] == ["make compare", "make test"]


def _run_block(containing: str) -> list[str]:
    """Run the one README Python block that contains ``containing``; its printed lines."""
    block = next(block for block in python_blocks() if containing in block)
    result = subprocess.run(
        [sys.executable, "-c", block], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout.strip().splitlines()


def test_the_first_environment_example_steps_a_paper_design_and_shows_free_modes():
    block = next(
        block for block in python_blocks() if 'gym.make("mount_env/EngineMount-v0"' in block
    )
    assert "np.zeros(22" not in block and "PAPER_DESIGNS" in block
    lines = _run_block('render_mode="rgb_array"')
    assert "free rotations: 0" in lines
    reward = float(lines[0].split()[1])
    assert -100.0 < reward < -90.0  # a Table 4 design: D of about 93 µm


def test_the_quickstart_says_what_make_installs_and_runs():
    """Issue 22: the README said "make compare prints" the Table 4 designs and "its dev extra";
    the Makefile's recipes are what it must describe."""
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    extras = re.search(r'-e "\.\[([\w,-]+)\]"', makefile).group(1).split(",")
    quickstart = README.split("## Quickstart", 1)[1].split("\n## ", 1)[0]
    assert " and ".join(f"`{extra}`" for extra in extras) in quickstart
    assert "--verify results/suite" in makefile.split("\ncompare:", 1)[1].split("\n\n", 1)[0]
    for path in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]:
        text = re.sub(r"\s+", " ", path.read_text(encoding="utf-8"))
        assert "make compare` prints" not in text, path.name


def test_the_model_is_cited_from_the_repository_not_an_outside_file():
    """A clone holds docs/model.md; every "§n" reference must point there (issue 10, item 22)."""
    sources = [
        ROOT / "README.md",
        *(ROOT / "docs").glob("*.md"),
        *(ROOT / "mount_env").rglob("*.py"),
    ]
    sources += [*(ROOT / "optimizers").rglob("*.py"), *(ROOT / "experiments").rglob("*.py")]
    outside = [str(p.relative_to(ROOT)) for p in sources if "MODEL.md" in p.read_text("utf-8")]
    assert not outside, f"these cite MODEL.md, which a clone does not contain: {outside}"
    model = (ROOT / "docs" / "model.md").read_text(encoding="utf-8")
    cited = set(
        re.findall(r"docs/model\.md §(\d+)", "\n".join(p.read_text("utf-8") for p in sources))
    )
    present = set(re.findall(r"^## (\d+)\.", model, flags=re.MULTILINE))
    assert cited <= present, (
        f"sections cited but absent from docs/model.md: {sorted(cited - present)}"
    )

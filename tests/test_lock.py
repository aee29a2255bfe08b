"""requirements.lock pins, with ``==``, every distribution that pyproject.toml asks for.

``make setup`` installs the lock and then the package with ``--no-deps``: a dependency missing
from the lock would be missing from the venv, and a range would let a fresh clone compute with
other versions than those behind ``results/``.
"""

import re
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import pytest
import tomllib
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements.lock"


def lock_lines(text: str) -> list[str]:
    return [s for line in text.splitlines() if (s := line.split("#", 1)[0].strip())]


def pins(text: str) -> dict[str, Requirement]:
    """The lock's requirements by normalised name; a name locked twice is an error."""
    out: dict[str, Requirement] = {}
    for line in lock_lines(text):
        req = Requirement(line)
        name = canonicalize_name(req.name)
        assert name not in out, f"{req.name} is locked twice"
        out[name] = req
    return out


def pinned_version(req: Requirement) -> Version:
    """The one exact version of a lock line; anything but a single ``==X`` is refused."""
    specs = list(req.specifier)
    assert len(specs) == 1, f"{req}: a lock line pins one version"
    spec = specs[0]
    assert spec.operator == "==" and "*" not in spec.version, f"{req}: not an exact pin"
    return Version(spec.version)


def declared() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    extras = project["optional-dependencies"]
    reqs = [*project["dependencies"], *extras["dev"], *extras["extra-optimizers"]]
    return [Requirement(r) for r in reqs]


def test_the_lock_pins_every_declared_dependency_exactly_and_within_its_range():
    locked = pins(LOCK.read_text(encoding="utf-8"))
    for name, req in locked.items():
        pinned_version(req)
        assert not req.marker and not req.url, f"{req}: a lock line is a plain name==version"
        assert name != "mount-env", "the package itself is installed from the checkout"
    for req in declared():
        name = canonicalize_name(req.name)
        assert name in locked, f"{req.name} (pyproject.toml) is not in requirements.lock"
        got = pinned_version(locked[name])
        # pyproject keeps ranges for library users; the lock must be one point inside them
        assert req.specifier.contains(got, prereleases=True), f"{req.name}=={got} not in {req}"
        for extra in req.extras:  # dask[distributed]: the extra's own packages are locked too
            assert canonicalize_name(extra) in locked, f"{req.name}[{extra}]"


def test_torch_is_pinned_to_the_public_version_of_the_cpu_build():
    """A ``+cpu`` label in the lock would not match the CPU index's wheel name on every pip;
    the public version does, and the README, the manual and the Makefile install that same
    version."""
    locked = pins(LOCK.read_text(encoding="utf-8"))
    torch = pinned_version(locked["torch"])
    assert torch.local is None, "torch is pinned without its local label"
    readme = "\n".join(
        p.read_text(encoding="utf-8") for p in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]
    )
    quoted = set(re.findall(r"torch==([0-9][0-9A-Za-z.+]*[0-9A-Za-z])", readme))
    assert quoted == {str(torch)}, f"README and docs/ quote torch {quoted}, the lock {torch}"
    try:
        installed = Version(version("torch"))
    except PackageNotFoundError:
        pytest.skip("torch is not installed here")
    if installed.public == torch.public:  # the lock's venv: it must be the CPU build
        assert installed.local in (None, "cpu"), f"torch {installed} is not the CPU build"


def test_the_setup_recipe_installs_the_lock_before_the_package_without_deps():
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    recipe = makefile.split("$(STAMP):", 1)[1].split("\n\n", 1)[0]
    assert "requirements.lock" in recipe.splitlines()[0], "the stamp depends on the lock"
    steps = [line.strip() for line in recipe.splitlines()[1:]]
    torch = next(i for i, s in enumerate(steps) if "torch==" in s)
    lock = next(i for i, s in enumerate(steps) if "-r requirements.lock" in s)
    package = next(i for i, s in enumerate(steps) if " -e " in s)
    assert torch < lock < package
    assert "--no-deps" in steps[package]
    assert "\nlock:" in makefile


@pytest.mark.parametrize(
    "line",
    ["numpy>=2.0", "numpy", "numpy==2.*", "numpy==2.0,<3", "numpy~=2.0"],
)
def test_anything_but_an_exact_pin_is_refused(line):
    with pytest.raises(AssertionError):
        for req in pins(line).values():
            pinned_version(req)


def test_the_makefile_says_what_its_torch_line_installs():
    """Issue 22: the comment promised "the CPU build of torch" for a plain ``pip install
    torch==X``, which gives a CUDA build from PyPI on Linux. The recipe installs the lock's pin;
    the comment may promise the CPU build only where the recipe asks for the CPU index."""
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    recipe = makefile.split("$(STAMP):", 1)[1].split("\n\n", 1)[0]
    line = next(s for s in recipe.splitlines() if "torch==" in s)
    assert "grep -i '^torch==' requirements.lock" in line, "torch's version is the lock's"
    comment = " ".join(s.lstrip("# ") for s in makefile.splitlines() if s.startswith("#"))
    comment = comment.split("PYTHON ?=", 1)[0]
    if "download.pytorch.org/whl/cpu" not in line:
        assert not re.search(r"install the CPU build of torch", comment), comment
    assert "requirements.lock" in comment.split("torch", 1)[1][:80]

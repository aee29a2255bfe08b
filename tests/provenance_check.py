"""Checks shared by the tests of every writer of a committed result: its provenance is there."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from mount_env.benchmark import provenance


def assert_record(prov: Mapping[str, Any], command: str | None = None) -> None:
    """A provenance dict: the command, this checkout's commit, every package's version (``None``
    where it is not installed) and this machine's platform."""
    assert set(prov) >= {"command", "commit", "versions", "platform"}, sorted(prov)
    assert prov["versions"] == provenance.package_versions()
    assert set(prov["versions"]) == set(provenance.PACKAGES)
    assert prov["platform"] == provenance.platform_info()
    assert prov["commit"] == provenance.git_commit()
    assert isinstance(prov["command"], str) and prov["command"].startswith("python ")
    if command is not None:
        assert prov["command"] == command


def assert_section(text: str, command: str | None = None) -> None:
    """A results.md's ``## Provenance`` section names every installed package of
    :data:`provenance.PACKAGES` with its version, the commit, the CPU, cores and OS."""
    assert text.count("## Provenance") == 1, "one Provenance section"
    section = text.split("## Provenance", 1)[1]
    versions = provenance.package_versions()
    for name, version in versions.items():
        if version is not None:
            assert f"{name} {version}" in section, name
    plat = provenance.platform_info()
    assert plat["cpu"] in section and f"{plat['cores']} logical cores" in section
    assert plat["os"] in section
    assert f"`{provenance.git_commit()}`" in section
    if command is not None:
        assert f"- command: `{command}`" in section

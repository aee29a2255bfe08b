"""The engine presets: read-only, valid, physically plausible, and documented in the manual."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pytest
import scipy.linalg
from oracle import mass_matrix, point_map

import mount_env
from mount_env import ENGINES, PAPER_ENGINE, EngineSpec
from mount_env.presets import (
    PRESETS,
    REFERENCES,
    SPEED_RANGES_RAD_S,
    firing_angles_from_order,
    readme_table,
)

ROOT = Path(__file__).resolve().parents[1]
NAMES = ["paper", "i3-car", "i4-car", "i4-car-balancer", "i6", "v6-60", "v8-crossplane"]
CARS = NAMES[1:]


def test_engines_is_a_read_only_mapping_of_the_seven_presets():
    assert isinstance(ENGINES, MappingProxyType)
    assert list(ENGINES) == NAMES
    assert mount_env.ENGINES is ENGINES
    assert ENGINES["paper"] is PAPER_ENGINE
    with pytest.raises(TypeError):
        ENGINES["paper"] = PAPER_ENGINE  # type: ignore[index]
    assert all(PRESETS[name].engine is ENGINES[name] for name in NAMES)
    assert isinstance(PRESETS[NAMES[1]].sources, MappingProxyType)


@pytest.mark.parametrize("name", NAMES)
def test_every_preset_passes_the_engine_checks_again(name):
    """Rebuilding from its own fields re-runs every validation of EngineSpec and changes nothing."""
    engine = ENGINES[name]
    assert isinstance(engine, EngineSpec)
    assert dataclasses.replace(engine) == engine


@pytest.mark.parametrize("name", CARS)
def test_firing_angles_are_even_and_each_a_tdc_of_its_cylinder(name):
    engine = ENGINES[name]
    firing = np.asarray(engine.firing_angles_deg)
    phases, banks = np.asarray(engine.crank_phases_deg), np.asarray(engine.banks_deg)
    assert np.all((firing >= 0.0) & (firing < 720.0))
    np.testing.assert_allclose(np.sort(firing), np.arange(engine.n_cylinders) * 720.0 / len(firing))
    residue = np.mod(firing + phases - banks, 360.0)
    assert np.all(np.minimum(residue, 360.0 - residue) < 1e-9), residue
    assert firing_angles_from_order(PRESETS[name].firing_order) == engine.firing_angles_deg


def test_firing_order_helper_refuses_a_cylinder_twice():
    assert firing_angles_from_order((1, 3, 4, 2)) == (0.0, 540.0, 180.0, 360.0)
    with pytest.raises(ValueError, match=r"firing_order.*1\.\.4.*\[1, 3, 3, 2\]"):
        firing_angles_from_order((1, 3, 3, 2))
    with pytest.raises(ValueError, match=r"firing_order.*\[1, 2, '3'\]"):
        firing_angles_from_order((1, 2, "3"))


def test_crank_layouts_are_the_named_ones():
    """Flat-plane four, 120° three and six (mirror-symmetric), split-pin V6, cross-plane V8."""
    phase = {name: np.asarray(ENGINES[name].crank_phases_deg) for name in NAMES}
    assert phase["i4-car"].tolist() == [0, 180, 180, 0]
    assert phase["i3-car"].tolist() == [0, 120, 240]
    six = phase["i6"]
    assert six.tolist() == six[::-1].tolist() and sorted(set(six)) == [0, 120, 240]
    v6 = phase["v6-60"].reshape(3, 2)  # throws of two pins, cylinders 2k+1 and 2k+2
    assert np.allclose(np.mod(v6[:, 0] - v6[:, 1], 360.0), 60.0)  # split pins 60° apart
    assert sorted(np.mod(v6[:, 0] - v6[0, 0], 360.0)) == [0.0, 120.0, 240.0]
    v8 = phase["v8-crossplane"].reshape(4, 2)
    assert np.all(v8[:, 0] == v8[:, 1])  # two cylinders per pin
    throws = np.mod(v8[:, 0] - v8[0, 0], 360.0)
    assert throws.tolist() == [0.0, 90.0, 270.0, 180.0]  # the cross plane
    assert np.allclose(np.abs(ENGINES["v8-crossplane"].bank_angles_deg), 45.0)
    assert np.allclose(np.abs(ENGINES["v6-60"].bank_angles_deg), 30.0)


@pytest.mark.parametrize("name", CARS)
def test_car_presets_use_the_couple_a_cycle_and_a_crank_axis_below_the_mass_centre(name):
    engine = ENGINES[name]
    assert engine.side_force_couple is True
    assert engine.pressure_cycle is not None
    assert engine.crank_axis_m[0] < 0.0
    assert 50e5 < max(engine.pressure_cycle.samples_pa) < 80e5  # a full-load gasoline peak


@pytest.mark.parametrize("name", CARS)
def test_balance_masses_are_the_documented_share(name):
    engine = ENGINES[name]
    r = engine.crank_radius_m
    inline = engine.bank_angles_deg is None
    expected = engine.rotating_mass_kg * r
    if not inline:
        expected += engine.reciprocating_mass_kg * r / 2.0
    assert engine.balance_mass_radius_kg_m == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("name", CARS)
def test_car_mounts_are_real_rubber_mounts(name):
    """Each local rate in the 10⁵–10⁶ N/m class, compression stiffer than shear."""
    k = np.asarray(ENGINES[name].mount_stiffness_n_m)
    assert np.all((k >= 1e5) & (k <= 1e6)), k
    assert k[0] > k[1] and k[0] > k[2]


# A three-mount layout of a car powertrain (body frame: X up, Z along the crank): one mount at
# each end of the crank a little above the mass centre, and a rear mount low and behind. Mount
# angles 0, so each mount's compression axis is vertical.
THREE_MOUNTS_M = np.array([[0.10, 0.0, -0.35], [0.10, 0.0, 0.35], [-0.15, -0.25, 0.0]])


def mount_modes(engine: EngineSpec) -> tuple[np.ndarray, np.ndarray]:
    """Natural frequencies (Hz) and the 6×6 modal kinetic-energy shares on THREE_MOUNTS_M."""
    stiffness = np.zeros((6, 6))
    for position in THREE_MOUNTS_M:
        t = point_map(position)
        stiffness += t.T @ np.diag(engine.mount_stiffness_n_m) @ t
    mass = mass_matrix(engine)
    eigenvalues, vectors = scipy.linalg.eigh(stiffness, mass)
    energy = vectors * (mass @ vectors) / np.einsum("jr,jk,kr->r", vectors, mass, vectors)
    return np.sqrt(eigenvalues) / (2 * math.pi), energy


@pytest.mark.parametrize("name", CARS)
def test_bounce_mode_on_three_mounts_is_in_the_usual_band(name):
    frequencies, energy = mount_modes(ENGINES[name])
    bounce = int(np.argmax(energy[0]))  # the mode with the largest share of vertical motion
    assert energy[0, bounce] > 0.5
    assert 5.0 <= frequencies[bounce] <= 20.0, frequencies
    assert frequencies[0] > 1.0  # the layout restrains every motion


@pytest.mark.parametrize("name", NAMES)
def test_every_field_of_every_preset_has_a_source(name):
    """Each EngineSpec field: a [reference], *assumed* with a reason, or a model default."""
    info = PRESETS[name]
    assert set(info.sources) == {f.name for f in dataclasses.fields(EngineSpec)}
    allowed = ("*assumed*", "default", "unused", "inline", "none", "§9", "derived")
    for field, text in info.sources.items():
        keys = re.findall(r"\[([a-z0-9.\-]+)\]", text)
        assert all(key in REFERENCES for key in keys), (field, text)
        assert keys or text.startswith(allowed), (field, text)
        if text.startswith("*assumed*"):
            assert len(text) > len("*assumed*"), (field, "say why")
    assert info.description and info.layout and info.speed_range_source


@pytest.mark.parametrize("name", NAMES)
def test_speed_range_holds_the_reference_speed(name):
    low, high = SPEED_RANGES_RAD_S[name]
    speed = ENGINES[name].speed_rad_s
    assert 0.0 < low <= speed <= high
    if name != "paper":
        assert 50.0 < low < 110.0 and 550.0 < high < 800.0  # 500–1000 rpm idle, 5000+ rpm high


def test_the_manual_engine_table_is_the_rendered_one():
    readme = (ROOT / "docs" / "engines.md").read_text(encoding="utf-8")
    found = re.search(r"<!-- engines-table -->\n(.*?)<!-- /engines-table -->", readme, re.S)
    assert found, "docs/engines.md needs the engines table between <!-- engines-table --> markers"
    assert found.group(1) == readme_table()
    for name in NAMES:
        assert f"| `{name}` |" in found.group(1)


def test_the_manual_shows_the_committed_engine_plots():
    readme = (ROOT / "docs" / "engines.md").read_text(encoding="utf-8")
    for picture in ("results/engines/i4-car-pressure.png", "results/engines/i4-car-spectrum.png"):
        assert f"](../{picture})" in readme
        assert (ROOT / picture).stat().st_size > 10_000


def _plot_script():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "plot_engines", ROOT / "experiments" / "plot_engines.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_plot_script_writes_the_same_two_pictures_every_time(tmp_path):
    script = _plot_script()
    first, second = tmp_path / "a", tmp_path / "b"
    assert script.main(["--out", str(first)]) == 0
    assert script.main(["--out", str(second)]) == 0
    for picture in ("i4-car-pressure.png", "i4-car-spectrum.png"):
        assert (first / picture).read_bytes() == (second / picture).read_bytes()


def test_plot_script_refuses_an_unknown_or_cycleless_engine(tmp_path, capsys):
    script = _plot_script()
    assert script.main(["--engine", "v12", "--out", str(tmp_path)]) == 2
    assert "--engine 'v12' is not a preset; known: paper, i3-car" in capsys.readouterr().err
    assert script.main(["--engine", "paper", "--out", str(tmp_path)]) == 2
    assert "has no pressure cycle" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("name", sorted(ENGINES))
def test_every_preset_rebuilds_from_its_dict_and_its_json(name):
    """EngineSpec(**as_dict()) is the engine, also after a trip through JSON (lists for
    tuples, the cycle as {"samples_pa": [...]})."""
    import json

    engine = ENGINES[name]
    assert EngineSpec(**engine.as_dict()) == engine
    rebuilt = EngineSpec(**json.loads(json.dumps(engine.as_dict())))
    assert rebuilt == engine and hash(rebuilt) == hash(engine)


def test_a_pressure_cycle_mapping_with_other_keys_is_refused():
    samples = list(ENGINES["i4-car"].pressure_cycle.samples_pa)
    with pytest.raises(ValueError, match=r"pressure_cycle must be None or a mount_env\.Press"):
        dataclasses.replace(ENGINES["i4-car"], pressure_cycle={"samples_pa": samples, "x": 1})

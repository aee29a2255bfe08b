"""Hypothesis strategies for engines and designs shared by the physics tests."""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from mount_env import PAPER_ENGINE, PAPER_SPACE

unit = st.floats(-1.0, 1.0, allow_nan=False)


def normalized_designs(n: int | None = None):
    shape = (PAPER_SPACE.dim,) if n is None else (n, PAPER_SPACE.dim)
    return arrays(np.float64, shape, elements=unit)


def physical_designs():
    return normalized_designs().map(PAPER_SPACE.to_physical)


@st.composite
def engines(draw):
    """Engines drawn around the paper preset: speed, masses, geometry, pressure and damping."""
    rod = draw(st.floats(0.08, 0.2))
    return dataclasses.replace(
        PAPER_ENGINE,
        speed_rad_s=draw(st.floats(50.0, 600.0)),
        rotating_mass_kg=draw(st.floats(0.5, 4.0)),
        reciprocating_mass_kg=draw(st.floats(0.5, 4.0)),
        piston_mass_kg=draw(st.floats(0.3, 3.0)),
        crank_radius_m=draw(st.floats(0.01, 0.9)) * rod * 0.5,
        rod_length_m=rod,
        gas_pressure_pa=draw(st.floats(0.0, 5e6)),
        bore_m=draw(st.floats(0.05, 0.12)),
        cylinder_pitch_m=draw(st.floats(0.05, 0.15)),
        balance_mass_radius_kg_m=draw(st.floats(0.0, 0.1)),
        mount_damping_s=draw(st.floats(0.0, 0.05)),
    )

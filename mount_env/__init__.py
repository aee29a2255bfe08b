"""mount-env: engine-mount design as a Gymnasium environment and an optimisation benchmark."""

from . import envs  # registers the Gymnasium environments (mount_env/EngineMount-v0, ...)
from .design import PAPER_DESIGNS, PAPER_SPACE, DesignSpace
from .engine import PAPER_ENGINE, EngineSpec, derived_masses
from .response import (
    Evaluation,
    RK45Result,
    SteadyStateResponse,
    evaluate,
    mount_peaks,
    natural_frequencies,
    peak_displacement,
    rigid_body_modes,
    simulate_rk45,
    steady_state,
)

__version__ = "0.1.0"

__all__ = [
    "PAPER_DESIGNS",
    "PAPER_ENGINE",
    "PAPER_SPACE",
    "DesignSpace",
    "EngineSpec",
    "Evaluation",
    "RK45Result",
    "SteadyStateResponse",
    "__version__",
    "derived_masses",
    "envs",
    "evaluate",
    "mount_peaks",
    "natural_frequencies",
    "peak_displacement",
    "rigid_body_modes",
    "simulate_rk45",
    "steady_state",
]

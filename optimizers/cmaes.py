"""CMA-ES (pycma) on the normalised box, with IPOP restarts while budget remains.

pycma draws its normal numbers through the ``randn`` option; handing it the run's Generator (and
``seed=nan``, "do nothing") keeps it off numpy's global random state, so runs are reproducible and
leave the caller's global state alone.
"""

from __future__ import annotations

from typing import Any, ClassVar

import cma
import numpy as np

from .base import AskTellOptimizer, Option
from .registry import register

__all__ = ["CMAES"]


@register("cmaes")
class CMAES(AskTellOptimizer):
    """pycma's CMA-ES with bounds [-1, 1]; each restart doubles the population (IPOP)."""

    description = "CMA-ES (pycma) with IPOP restarts on the box [-1, 1]"
    kind = "population"
    options: ClassVar[dict[str, Option]] = {
        "sigma0": Option(
            0.3, "initial step size (the box is 2 wide)", "float", low=0.0, low_open=True, high=2.0
        ),
        "x0": Option(
            "random",
            "initial mean: drawn uniformly in the box, or its centre",
            "str",
            choices=("random", "zero"),
        ),
        "popsize": Option(
            None, "first population size; None is pycma's 4 + 3 ln(dim)", "int", low=2, none_ok=True
        ),
        "incpopsize": Option(2.0, "population factor at each restart (IPOP)", "float", low=1.0),
        "restarts": Option(True, "restart while budget remains once pycma stops", "bool"),
    }

    def __init__(self, dim: int, budget: int, rng: np.random.Generator, **options: Any) -> None:
        super().__init__(dim, budget, rng, **options)
        self.es: cma.CMAEvolutionStrategy | None = None
        self._popsize = self.config["popsize"]
        self._asked: list[np.ndarray] | None = None
        self._done = False
        self.extra = {"restarts": 0, "popsizes": [], "stop_reasons": []}

    def _randn(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)

    def _start(self) -> None:
        x0 = (
            self.rng.uniform(-1.0, 1.0, self.dim)
            if self.config["x0"] == "random"
            else np.zeros(self.dim)
        )
        opts: dict[str, Any] = {
            "bounds": [-1.0, 1.0],
            "seed": np.nan,
            "randn": self._randn,
            "verbose": -9,
            "verb_disp": 0,
            "verb_log": 0,
        }
        if self._popsize is not None:
            opts["popsize"] = self._popsize
        if self.dim == 1:
            # pycma 4.x fails in 1-D when it caps the std at a third of the bound range
            # (DiagonalDecoding.set_i on an uninitialised scaling); lift the cap there only.
            opts["maxstd"] = np.inf
        self.es = cma.CMAEvolutionStrategy(x0, self.config["sigma0"], opts)
        self._popsize = self.es.popsize
        self.extra["popsizes"].append(int(self.es.popsize))

    def ask(self) -> np.ndarray:
        if self.es is None:
            self._start()
        elif self.es.stop():
            self.extra["stop_reasons"].append(sorted(self.es.stop()))
            self._popsize = round(self._popsize * self.config["incpopsize"])
            self.extra["restarts"] += 1
            self._start()
        self._asked = self.es.ask()
        return np.array(self._asked, dtype=float)

    def tell(self, X: np.ndarray, values: np.ndarray) -> None:
        if self._asked is None or len(values) != len(self._asked):
            raise RuntimeError("tell() must get the values of the batch that ask() returned")
        self.es.tell(self._asked, [float(v) for v in values])
        self._asked = None

    def stop(self) -> bool:
        if not self._done and not self.config["restarts"] and self.es is not None:
            if self.es.stop():
                self.extra["stop_reasons"].append(sorted(self.es.stop()))
                self._done = True
        return self._done

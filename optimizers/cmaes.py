"""CMA-ES (pycma) on the normalised box, restarted while budget remains: IPOP, or BIPOP.

The restart strategies are those of pycma's ``cma.fmin2(..., restarts=, incpopsize=, bipop=)``,
run as an ask/tell loop rather than by calling ``fmin2``, for three reasons: the runner evaluates
whole batches and owns the budget (``fmin2`` calls the objective itself); the constrained path
feeds pycma's augmented Lagrangian cached evaluations (``fmin_con2`` would evaluate objective and
constraints apart); and ``fmin2``'s BIPOP draws its random step-size factor and population size
from numpy's *global* generator, which a seeded run must neither read nor move.

The loop follows ``fmin2``: after the first run (population p0) each large-population restart
has population ``p0 * incpopsize**k`` (k such restarts so far; IPOP doubles it). BIPOP also
interleaves local runs whenever the small runs have spent fewer evaluations than the large ones
(the first run counts as small): step size ``sigma0 * 0.01**u``, population
``int(p0 * incpopsize**(k * v**2))``, and at most half the large runs' evaluations
(``maxiter``), u and v uniform on [0, 1) drawn from the run's Generator in ``fmin2``'s order.
Two details differ from ``fmin2`` on purpose: each run evaluates pycma's defaults for its own
population (``fmin2`` carries the first run's evaluated options on, so e.g. the mirrored sampling
chosen for a population below 6 stays on at every larger one), and p0 is the first run's integer
population (``fmin2`` multiplies the unrounded ``4 + 3 ln d``). With an integer ``popsize`` of 6
or more neither detail matters, and ``tests/test_optimizers_external.py`` checks the loop against
``fmin2`` itself, evaluation for evaluation, for both strategies.

pycma draws its normal numbers through the ``randn`` option; handing it the run's Generator (and
``seed=nan``, "do nothing") keeps it off numpy's global random state, so runs are reproducible and
leave the caller's global state alone.

Constraints are pycma's own augmented Lagrangian, :class:`cma.ConstrainedFitnessAL`. The runner
evaluates each batch once; the AL is then fed each row's cached objective and constraint values
(its ``fun`` and ``constraints`` read the row being scored, they evaluate nothing), CMA-ES is told
the AL fitness, and the AL coefficients are updated from the best row of the batch
(``which="best"``: no extra evaluation). Each restart starts a fresh AL, as pycma's own
``es.optimize(cfun, callback=cfun.update)`` loop would. On an unconstrained problem (m = 0) the
AL is never built and CMA-ES is told the values themselves, exactly as before constraints existed.

``extra`` records each run's population (``popsizes``), the evaluations told to it
(``run_evaluations``; a last batch cut by the budget is never told), why each finished run stopped
(``stop_reasons``), the number of ``restarts`` and, with BIPOP, each run's ``regimes``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import cma
import numpy as np

from .base import AskTellOptimizer, Option, check_size, option_error
from .registry import register

# pycma's augmented Lagrangian builds its loggers (and creates ./outcmaes/) in its constructor,
# before the ``logging=0`` of ConstrainedFitnessAL reaches it. pycma's own comment names this
# switch as the way to turn that logging off; a library run must not write into the cwd.
cma.constraints_handler._Logger = cma.logger.LoggerDummy

__all__ = ["CMAES"]


@register("cmaes")
class CMAES(AskTellOptimizer):
    """pycma's CMA-ES with bounds [-1, 1], restarted as ``cma.fmin2`` does: IPOP or BIPOP."""

    description = "CMA-ES (pycma) with IPOP restarts (BIPOP as an option) on the box [-1, 1]"
    kind = "population"
    handles_constraints = True
    options: ClassVar[dict[str, Option]] = {
        "sigma0": Option(
            0.3, "initial step size (the box is 2 wide)", "float", low=0.0, low_open=True, high=2.0
        ),
        "x0": Option(
            "random",
            "initial mean of each run: drawn uniformly in the box, or its centre",
            "str",
            choices=("random", "zero"),
        ),
        "popsize": Option(
            None, "first population size; None is pycma's 4 + 3 ln(dim)", "int", low=2, none_ok=True
        ),
        "incpopsize": Option(
            2.0, "population factor at each large-population restart (IPOP)", "float", low=1.0
        ),
        "restarts": Option(True, "restart while budget remains once pycma stops", "bool"),
        "bipop": Option(
            False,
            "BIPOP: interleave small-population local restarts with the IPOP ones (fmin2's bipop)",
            "bool",
        ),
    }

    def __init__(self, dim: int, budget: int, rng: np.random.Generator, **options: Any) -> None:
        super().__init__(dim, budget, rng, **options)
        self.es: cma.CMAEvolutionStrategy | None = None
        self._asked: list[np.ndarray] | None = None
        self._done = False
        self._al: cma.ConstrainedFitnessAL | None = None
        self._row: tuple[float, list[float]] = (np.nan, [])
        # fmin2's restart bookkeeping: runs so far, small-population ones, evaluations per regime
        self._irun = 0
        self._runs_with_small = 0
        self._run_evals = 0
        self._regime = "small"  # BIPOP accounts the first run on the small budget, as fmin2
        self._evals = {"small": 0, "large": 0}
        self._popsize0 = 0
        self._maxiter0 = 0.0
        self.extra = {"restarts": 0, "popsizes": [], "run_evaluations": [], "stop_reasons": []}
        if self.config["bipop"]:
            self.extra["regimes"] = []

    @classmethod
    def check_options(cls, options: dict[str, Any], dim: int, budget: int) -> None:
        owner, popsize = cls.name or cls.__name__, options["popsize"]
        if popsize is not None:
            if popsize > budget:  # never evaluated in full, so never told: no CMA-ES at all
                raise option_error(
                    owner,
                    "popsize",
                    popsize,
                    f"at most the budget, {budget} (a larger first population is never "
                    "evaluated in full, so CMA-ES never updates), or None",
                )
            check_size(owner, "popsize", popsize, popsize, dim, "a population (popsize points)")
        if options["bipop"] and not options["restarts"]:
            raise option_error(
                cls.name or cls.__name__,
                "bipop",
                True,
                "False when restarts=False (BIPOP is a restart strategy)",
            )

    def _randn(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)

    def _x0(self) -> np.ndarray:
        if self.config["x0"] == "random":
            return self.rng.uniform(-1.0, 1.0, self.dim)
        return np.zeros(self.dim)

    def _first_options(self) -> dict[str, Any]:
        opts: dict[str, Any] = {
            "bounds": [-1.0, 1.0],
            "seed": np.nan,
            "randn": self._randn,
            "verbose": -9,
            "verb_disp": 0,
            "verb_log": 0,
        }
        if self.config["popsize"] is not None:
            opts["popsize"] = self.config["popsize"]
        if self.dim == 1:
            # pycma 4.x fails in 1-D when it caps the std at a third of the bound range
            # (DiagonalDecoding.set_i on an uninitialised scaling); lift the cap there only.
            opts["maxstd"] = np.inf
        return opts

    def _start(self, opts: Any, sigma_factor: float = 1.0) -> None:
        self.es = cma.CMAEvolutionStrategy(self._x0(), sigma_factor * self.config["sigma0"], opts)
        self._al = None  # a fresh augmented Lagrangian for each restart
        self._run_evals = 0
        self.extra["popsizes"].append(int(self.es.popsize))
        self.extra["run_evaluations"].append(0)
        if self.config["bipop"]:
            self.extra["regimes"].append(self._regime)

    def _restart(self) -> None:
        """The next run, as ``cma.fmin2`` would start it after ``self.es`` stopped."""
        self.extra["stop_reasons"].append(sorted(self.es.stop()))
        if self._irun == 0:
            self._popsize0, self._maxiter0 = self.es.popsize, self.es.opts["maxiter"]
        if self.config["bipop"]:
            self._evals[self._regime] += self._run_evals
        self._irun += 1
        self.extra["restarts"] += 1
        opts = self._first_options()
        incpopsize = self.config["incpopsize"]
        sigma_factor = 1.0
        if self.config["bipop"] and self._evals["small"] < max(1, self._evals["large"]):
            self._regime = "small"  # a local run: a smaller step, a randomly enlarged population
            self._runs_with_small += 1
            sigma_factor = 0.01 ** self.rng.uniform()
            factor = incpopsize ** (self._irun - self._runs_with_small)
            opts["popsize"] = int(self._popsize0 * factor ** (self.rng.uniform() ** 2))
            opts["maxiter"] = min(self._maxiter0, 0.5 * self._evals["large"] / opts["popsize"])
        else:
            self._regime = "large"
            large = self._irun - self._runs_with_small
            opts["popsize"] = round(self._popsize0 * incpopsize**large)
        self._start(opts, sigma_factor)

    def ask(self) -> np.ndarray:
        if self.es is None:
            self._start(self._first_options())
        elif self.es.stop():
            self._restart()
        self._asked = self.es.ask()
        return np.array(self._asked, dtype=float)

    def tell(
        self, X: np.ndarray, values: np.ndarray, constraints: np.ndarray | None = None
    ) -> None:
        if self._asked is None or len(values) != len(self._asked):
            raise RuntimeError("tell() must get the values of the batch that ask() returned")
        if constraints is None or np.shape(constraints)[1] == 0:
            self.es.tell(self._asked, [float(v) for v in values])
        else:
            if np.shape(constraints)[0] != len(self._asked):
                raise RuntimeError("tell() must get the constraints of the batch ask() returned")
            self.es.tell(self._asked, self._al_fitness(values, constraints))
            self._al.update(self.es)
            lam, mu = self._al.al.lam, self._al.al.mu
            self.extra["al_lam"] = None if lam is None else np.asarray(lam, dtype=float).tolist()
            self.extra["al_mu"] = None if mu is None else np.asarray(mu, dtype=float).tolist()
        self._run_evals += len(values)
        self.extra["run_evaluations"][-1] = self._run_evals
        self._asked = None

    # pycma's AL calls these for the row it scores: they return the cached values, not evaluate
    def _cached_value(self, x: np.ndarray) -> float:
        return self._row[0]

    def _cached_constraints(self, x: np.ndarray) -> list[float]:
        return self._row[1]

    def _al_fitness(self, values: np.ndarray, constraints: np.ndarray) -> list[float]:
        """The augmented-Lagrangian fitness of the asked rows, from their cached evaluations."""
        if self._al is None:
            self._al = cma.ConstrainedFitnessAL(
                self._cached_value,
                self._cached_constraints,
                dimension=self.dim,
                archives=False,
                logging=0,  # pycma would otherwise write outcmaes/ into the working directory
            )
        fitness = []
        for x, f, g in zip(self._asked, values, constraints, strict=True):
            self._row = (float(f), [float(v) for v in g])
            fitness.append(float(self._al(x)))
        return fitness

    def stop(self) -> bool:
        if not self._done and not self.config["restarts"] and self.es is not None:
            if self.es.stop():
                self.extra["stop_reasons"].append(sorted(self.es.stop()))
                self._done = True
        return self._done

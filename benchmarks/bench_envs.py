"""Vector-environment speed of every registered id, side by side in one run; prints JSON.

    .venv/bin/python benchmarks/bench_envs.py [--quick] [--num-envs 1024] [--update] [--output PATH]

The environments are stepped in turn within each repeat, so that the ratios compare them under
the same machine load; every figure is a median over the repeats. ``per_engine_draw`` is
EngineMountRandomized-v0 drawing its engines one by one (``EngineRanges.sample`` and ``apply``
per sub-environment, each engine fully validated), as it did before the vectorised draw.
The run records its machine, versions, date and load; it goes to out/benchmarks/last_envs_run.json
(git-ignored) and, with --update, replaces the committed benchmarks/last_envs_run.json.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from typing import Any

import gymnasium as gym
import numpy as np

import mount_env  # noqa: F401  (registers the environments)
from mount_env.envs import ENV_IDS, EngineMountRandomizedVectorEnv, EngineRanges
from mount_env.envs._core import engine_context

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # for _record
import _record

from mount_env._help import HelpFormatter

BASELINE = "mount_env/EngineMount-v0"
RANDOMIZED = "mount_env/EngineMountRandomized-v0"


class PerEngineDrawVectorEnv(EngineMountRandomizedVectorEnv):
    """The randomized vector env with the one-engine-at-a-time draw, for comparison only.

    It overrides the real reset hook, ``_draw_scenarios_batch``, with what each single env's
    ``_draw_scenarios`` does (member, ``sample``, ``apply`` per scenario, ``engine_context``),
    so that the same seeds give the same engines; :func:`_check_same_draws` verifies it.
    """

    def _draw_scenarios_batch(self, mask: np.ndarray) -> dict[str, Any]:
        n_members = len(self.problems)
        for i in np.flatnonzero(mask).tolist():
            rng = self._rng(i)
            if n_members > 1:
                self._members[i] = int(rng.integers(n_members))
            member = self.problems[int(self._members[i])]
            self._factors[i] = self.ranges.sample(rng)
            self._scenarios[i] = tuple(
                EngineRanges.apply(engine, self._factors[i]) for engine in member.scenarios
            )
            context = engine_context(self._scenarios[i][0], self._reference)
            self._observations[i, : context.size] = context
            if n_members > 1:
                self._observations[i, context.size :] = np.eye(n_members)[self._members[i]]
        return self._episode_batch()


def _check_same_draws(num_envs: int) -> None:
    """The baseline must draw what the vectorised draw does, else the ratio compares other work."""
    fast = gym.make_vec(RANDOMIZED, num_envs=num_envs, vectorization_mode="vector_entry_point")
    slow = PerEngineDrawVectorEnv(num_envs)
    obs_fast, info_fast = fast.reset(seed=1)
    obs_slow, info_slow = slow.reset(seed=1)
    if not (
        np.array_equal(obs_fast, obs_slow)
        and np.array_equal(info_fast["engine_factors"], info_slow["engine_factors"])
    ):
        raise RuntimeError("the per-engine baseline draws other engines than the vectorised draw")


def _environments(num_envs: int) -> dict[str, gym.vector.VectorEnv]:
    envs = {
        env_id: gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point")
        for env_id in ENV_IDS
    }
    envs["per_engine_draw"] = PerEngineDrawVectorEnv(num_envs)
    return envs


def bench(num_envs: int, steps: int, repeats: int) -> dict[str, float]:
    _check_same_draws(min(num_envs, 64))
    envs = _environments(num_envs)
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (num_envs, 22)).astype(np.float32)
    for env in envs.values():
        env.reset(seed=0)
        env.step(actions)  # warm-up: compilation, caches
    times: dict[str, list[float]] = {name: [] for name in envs}
    for _ in range(repeats):
        for name, env in envs.items():
            start = time.perf_counter()
            for _ in range(steps):
                env.step(actions)
            times[name].append((time.perf_counter() - start) / steps)
    rates = {name: num_envs / statistics.median(t) for name, t in times.items()}
    out: dict[str, float] = {}
    for env_id in ENV_IDS:
        short = env_id.split("/")[1]
        out[f"{short}_vector_{num_envs}_steps_per_s"] = rates[env_id]
        if env_id != BASELINE:
            out[f"{short}_over_EngineMount-v0"] = rates[env_id] / rates[BASELINE]
    out[f"randomized_per_engine_draw_{num_envs}_steps_per_s"] = rates["per_engine_draw"]
    out["randomized_per_engine_draw_over_EngineMount-v0"] = (
        rates["per_engine_draw"] / rates[BASELINE]
    )
    out["vectorised_draw_speedup"] = rates[RANDOMIZED] / rates["per_engine_draw"]
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        formatter_class=HelpFormatter, description=__doc__.split("\n")[0]
    )
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    parser.add_argument("--num-envs", type=int, default=1024, help="sub-environments (1024)")
    _record.add_arguments(parser)
    args = parser.parse_args(argv)
    if args.num_envs < 1:
        parser.error(f"--num-envs must be an integer >= 1, got {args.num_envs}")
    result: dict[str, object] = {
        "provenance": _record.start(),
        "quick": args.quick,
        "num_envs": args.num_envs,
    }
    result.update(bench(args.num_envs, 2 if args.quick else 10, 3 if args.quick else 15))
    print(json.dumps(result, indent=2))
    print(f"(measured on {_record.machine_line(result['provenance'])})", file=sys.stderr)
    for path in _record.write(result, "last_envs_run", args):
        print(f"(written to {path})", file=sys.stderr)


if __name__ == "__main__":
    main()

"""PPO training speed through mount_env.sb3 (one batched call per step) against DummyVecEnv.

    .venv/bin/python benchmarks/bench_rl.py [--quick] [--env-id ID] [--n-envs 1 16 64 256]
                                            [--numba-threads 1] [--update] [--output PATH]

For every number of sub-environments, PPO learns on ``mount_env.sb3.make_vec_env`` and on SB3's
``DummyVecEnv`` over the same single environments (``gym.make``), in turn within each repeat so
that both see the same machine load; every figure is a median over the repeats. Each run is timed
by phase, in µs per environment step:

- ``physics``: inside the Gymnasium environments' own ``step``/``reset`` (the one vector-env call
  per step for the adapter; the N single-env calls, wrappers included, for DummyVecEnv);
- ``vec_env``: the rest of ``VecEnv.step``/``reset`` (the adapter's infos to per-env dicts;
  DummyVecEnv's loop, buffers and deep copies);
- ``policy_forward``: the policy's forward passes while collecting rollouts;
- ``train``: ``model.train()``, the gradient epochs over each rollout;
- ``sb3_rest``: everything else in ``learn`` (tensors, rollout buffer, callbacks, clipping).

Torch and numba run on one thread each (``--numba-threads`` to change): one core per training
run, and on a shared machine numba's idle threads only compete for it. Prints a markdown table
and writes the JSON, with the machine, versions, date and load, to ``--output`` or
out/benchmarks/last_rl_run.json (git-ignored); ``--update`` also replaces the committed
benchmarks/last_rl_run.json.
"""

from __future__ import annotations

import argparse
import functools
import os
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numba
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper

import mount_env  # noqa: F401  (registers the environments)
from mount_env.envs import ENV_IDS
from mount_env.sb3 import make_vec_env

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # for _record
import _record

from mount_env._help import HelpFormatter

PHASES = ("physics", "vec_env", "policy_forward", "train", "sb3_rest")
IMPLEMENTATIONS = ("adapter", "dummy")


class Clock:
    """Accumulated seconds per phase; ``wrap`` times every call of a function."""

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(("physics", "vec_env", "policy_forward", "train"), 0.0)

    def wrap(self, phase: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(fn)
        def timed(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[phase] += time.perf_counter() - start

        return timed


class TimedVecEnv(VecEnvWrapper):
    """Times the whole VecEnv ``reset`` and ``step_wait`` (physics included, subtracted later)."""

    def __init__(self, venv: VecEnv, clock: Clock) -> None:
        super().__init__(venv)
        self.clock = clock

    def reset(self) -> Any:
        start = time.perf_counter()
        try:
            return self.venv.reset()
        finally:
            self.clock.seconds["vec_env"] += time.perf_counter() - start

    def step_wait(self) -> Any:
        start = time.perf_counter()
        try:
            return self.venv.step_wait()
        finally:
            self.clock.seconds["vec_env"] += time.perf_counter() - start


def build(implementation: str, env_id: str, n_envs: int, clock: Clock) -> VecEnv:
    """The VecEnv, its Gymnasium environments' step and reset timed as ``physics``."""
    if implementation == "adapter":
        env = make_vec_env(env_id, n_envs)
        inner = [env.venv]
    else:
        env = DummyVecEnv([lambda: gym.make(env_id) for _ in range(n_envs)])
        inner = env.envs
    for gym_env in inner:
        gym_env.step = clock.wrap("physics", gym_env.step)
        gym_env.reset = clock.wrap("physics", gym_env.reset)
    return TimedVecEnv(env, clock)


def measure(
    implementation: str, env_id: str, n_envs: int, n_steps: int, rollouts: int
) -> dict[str, float]:
    """One PPO run of ``rollouts`` rollouts (after an untimed warm-up rollout)."""
    clock = Clock()
    env = build(implementation, env_id, n_envs, clock)
    rollout = n_steps * n_envs
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=n_steps,
        batch_size=min(256, rollout),
        n_epochs=5,
        seed=0,
        device="cpu",
        verbose=0,
    )
    model.learn(total_timesteps=rollout)  # warm-up: torch, numba, caches
    clock.seconds = dict.fromkeys(clock.seconds, 0.0)
    model.policy.forward = clock.wrap("policy_forward", model.policy.forward)
    model.train = clock.wrap("train", model.train)
    steps = rollouts * rollout
    start = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - start
    env.close()
    seconds = dict(clock.seconds)
    seconds["vec_env"] -= seconds["physics"]
    seconds["sb3_rest"] = wall - sum(seconds.values())
    out = {"steps_per_s": steps / wall}
    out.update({f"{phase}_us_per_step": seconds[phase] / steps * 1e6 for phase in PHASES})
    return out


def bench(
    env_id: str, n_envs_list: list[int], n_steps: int, rollouts: int, repeats: int
) -> dict[str, Any]:
    runs: dict[tuple[int, str], list[dict[str, float]]] = {
        (n, impl): [] for n in n_envs_list for impl in IMPLEMENTATIONS
    }
    for _ in range(repeats):
        for n in n_envs_list:
            for impl in IMPLEMENTATIONS:
                runs[n, impl].append(measure(impl, env_id, n, n_steps, rollouts))
    rows = []
    for n in n_envs_list:
        row: dict[str, Any] = {"n_envs": n}
        for impl in IMPLEMENTATIONS:
            for key in runs[n, impl][0]:
                row[f"{impl}_{key}"] = statistics.median(r[key] for r in runs[n, impl])
        row["adapter_over_dummy_speed_ratio"] = (
            row["adapter_steps_per_s"] / row["dummy_steps_per_s"]
        )
        rows.append(row)
    return {"rows": rows}


def markdown(rows: list[dict[str, Any]]) -> str:
    """The speed table and the per-phase table (µs per environment step)."""
    lines = [
        "| n_envs | adapter steps/s | DummyVecEnv steps/s | adapter / DummyVecEnv |",
        "|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['n_envs']} | {r['adapter_steps_per_s']:,.0f} | {r['dummy_steps_per_s']:,.0f} "
            f"| **{r['adapter_over_dummy_speed_ratio']:.2f}** |"
        )
    lines += [
        "",
        "| n_envs | VecEnv | " + " | ".join(PHASES) + " | total (µs per env step) |",
        "|---:|---|" + "---:|" * (len(PHASES) + 1),
    ]
    for r in rows:
        for impl, label in (("adapter", "adapter"), ("dummy", "DummyVecEnv")):
            phases = [r[f"{impl}_{phase}_us_per_step"] for phase in PHASES]
            cells = " | ".join(f"{p:.1f}" for p in phases)
            lines.append(f"| {r['n_envs']} | {label} | {cells} | {sum(phases):.1f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        formatter_class=HelpFormatter, description=__doc__.split("\n")[0]
    )
    parser.add_argument("--quick", action="store_true", help="fewer rollouts and repeats")
    parser.add_argument("--env-id", default="mount_env/EngineMount-v0", help="a mount_env id")
    parser.add_argument(
        "--n-envs", type=int, nargs="+", default=[1, 16, 64, 256], help="sub-environment counts"
    )
    parser.add_argument("--n-steps", type=int, default=32, help="PPO steps per env and rollout")
    parser.add_argument("--numba-threads", type=int, default=1, help="numba threads (1)")
    _record.add_arguments(parser)
    args = parser.parse_args(argv)
    if args.env_id not in ENV_IDS:
        parser.error(f"--env-id must be one of {list(ENV_IDS)}, got {args.env_id!r}")
    bad = [n for n in args.n_envs if n < 1]
    if bad:
        parser.error(f"--n-envs must be integers >= 1, got {bad[0]}")
    if args.n_steps < 2:
        parser.error(f"--n-steps must be an integer >= 2, got {args.n_steps}")
    if not 1 <= args.numba_threads <= numba.config.NUMBA_NUM_THREADS:
        parser.error(
            f"--numba-threads must be in [1, {numba.config.NUMBA_NUM_THREADS}], "
            f"got {args.numba_threads}"
        )
    torch.set_num_threads(1)
    numba.set_num_threads(args.numba_threads)
    rollouts, repeats = (1, 1) if args.quick else (3, 3)
    result: dict[str, Any] = {
        "provenance": _record.start(),
        "threads": {"torch": torch.get_num_threads(), "numba": numba.get_num_threads()},
        "quick": args.quick,
        "env_id": args.env_id,
        "ppo": {"n_steps": args.n_steps, "batch_size": "min(256, rollout)", "n_epochs": 5},
        "rollouts_timed": rollouts,
        "repeats": repeats,
    }
    result.update(bench(args.env_id, args.n_envs, args.n_steps, rollouts, repeats))
    print(f"Measured on {_record.machine_line(result['provenance'])}:\n")
    print(markdown(result["rows"]))
    for path in _record.write(result, "last_rl_run", args):
        print(f"\n(written to {path})")


if __name__ == "__main__":
    main()

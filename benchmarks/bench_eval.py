"""Evaluation speed, measured side by side in one run; prints one JSON object.

    .venv/bin/python benchmarks/bench_eval.py [--quick]

Every figure is the median of several repeats. The machine is shared and noisy, so compare the
ratios measured here together rather than absolute rates across runs.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from importlib.metadata import version

import numpy as np


def _median_seconds(function, repeats: int) -> float:
    function()  # warm-up: compilation, caches
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def _per_call_seconds(function, calls: int, repeats: int) -> float:
    def many() -> None:
        for _ in range(calls):
            function()

    return _median_seconds(many, repeats) / calls


def bench_batch(batch_size: int, repeats: int) -> dict[str, float]:
    from mount_env import PAPER_SPACE, peak_displacement

    designs = PAPER_SPACE.sample(np.random.default_rng(0), batch_size)
    out = {}
    for backend in ("numba", "numpy"):
        seconds = _median_seconds(lambda b=backend: peak_displacement(designs, backend=b), repeats)
        out[f"batch_{batch_size}_{backend}_designs_per_s"] = batch_size / seconds
    out["numba_over_numpy_batch_speedup"] = (
        out[f"batch_{batch_size}_numba_designs_per_s"]
        / out[f"batch_{batch_size}_numpy_designs_per_s"]
    )
    # How much the second core gives on this machine: the same batch on one compiled thread.
    import numba

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        one = _median_seconds(lambda: peak_displacement(designs, backend="numba"), repeats)
    finally:
        numba.set_num_threads(threads)
    out[f"batch_{batch_size}_numba_1_thread_designs_per_s"] = batch_size / one
    out["numba_threads"] = threads
    out["numba_thread_speedup"] = out[f"batch_{batch_size}_numba_designs_per_s"] * one / batch_size
    return out


def bench_single(calls: int, repeats: int) -> dict[str, float]:
    from mount_env import PAPER_DESIGNS, peak_displacement

    design = np.array(PAPER_DESIGNS["paper-run-1"])
    out = {}
    for backend in ("numba", "numpy"):
        seconds = _per_call_seconds(
            lambda b=backend: peak_displacement(design, backend=b), calls, repeats
        )
        out[f"single_design_{backend}_us_per_call"] = seconds * 1e6
    return out


def bench_harmonic_vs_rk45(repeats: int, batched_designs_per_s: float) -> dict[str, float]:
    from mount_env import PAPER_DESIGNS, peak_displacement, simulate_rk45, steady_state

    design = np.array(PAPER_DESIGNS["paper-run-1"])
    response = steady_state(design)
    reference = response.peak_m
    # RK45 has to start on the orbit (from rest the transient lasts minutes of engine time) and
    # sample one period densely enough for its sampled peak to match D to 1e-6.
    settings = {"rtol": 1e-8, "atol": 1e-13, "samples_per_period": 4000}

    def rk45() -> float:
        run = simulate_rk45(
            design, duration_s=response.period_s, initial_state=response.state(0.0), **settings
        )
        return run.peak()

    rk45_peak = rk45()
    rk45_seconds = _median_seconds(rk45, max(1, repeats // 2))
    harmonic_seconds = _per_call_seconds(lambda: peak_displacement(design), 2000, repeats)
    return {
        "rk45_relative_error_of_d": abs(rk45_peak / reference - 1.0),
        "rk45_seconds_per_design": rk45_seconds,
        "harmonic_seconds_per_design": harmonic_seconds,
        "harmonic_over_rk45_speed_ratio": rk45_seconds / harmonic_seconds,
        "harmonic_batched_over_rk45_speed_ratio": rk45_seconds * batched_designs_per_s,
    }


def bench_vector_env(num_envs: int, steps: int, repeats: int) -> dict[str, float]:
    import gymnasium as gym

    import mount_env  # noqa: F401  (registers the environments)

    env_id = "mount_env/EngineMount-v0"
    single = gym.make(env_id)
    single.reset(seed=0)
    action = single.action_space.sample()

    def step_single() -> None:
        _, _, terminated, truncated, _ = single.step(action)
        if terminated or truncated:
            single.reset()

    single_seconds = _per_call_seconds(step_single, steps, repeats)
    vector = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point")
    vector.reset(seed=0)
    actions = np.tile(action, (num_envs, 1))
    vector_seconds = _median_seconds(lambda: vector.step(actions), repeats) / num_envs
    single.close()
    vector.close()
    return {
        "single_env_steps_per_s": 1.0 / single_seconds,
        f"vector_env_{num_envs}_steps_per_s": 1.0 / vector_seconds,
        "vector_over_single_env_speedup": single_seconds / vector_seconds,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    args = parser.parse_args()
    repeats = 3 if args.quick else 15
    result: dict[str, object] = {
        "machine": {
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "python": sys.version.split()[0],
        },
        "versions": {
            name: version(name)
            for name in ("mount-env", "numpy", "scipy", "numba", "gymnasium", "stable-baselines3")
        },
    }
    result.update(bench_batch(4096, repeats))
    result.update(bench_single(200 if args.quick else 2000, repeats))
    result.update(bench_harmonic_vs_rk45(repeats, result["batch_4096_numba_designs_per_s"]))
    result.update(bench_vector_env(1024, 200 if args.quick else 2000, repeats))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

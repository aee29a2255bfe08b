"""Evaluation speed, measured side by side in one run; prints one JSON object.

    .venv/bin/python benchmarks/bench_eval.py [--quick] [--update] [--output PATH]

Every figure is the median of several repeats. The machine is shared and noisy, so compare the
ratios measured here together rather than absolute rates across runs. The run records its
machine, versions, date and load, goes to out/benchmarks/last_run.json (git-ignored) and, with
--update, replaces the committed benchmarks/last_run.json.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # for _previous_kernel, _record

import _record

from mount_env._help import HelpFormatter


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


def _one_thread(function):
    """Run ``function`` with numba on one thread (the figures the issue's targets are set in)."""
    import numba

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        return function()
    finally:
        numba.set_num_threads(threads)


def bench_batch(batch_size: int, repeats: int) -> dict[str, float]:
    """The paper preset's batch, now and before issue 11, and a cycle engine's, on one thread.

    The three are timed in interleaved rounds (each round times each once), so that a change of
    load on the shared machine hits them alike; the medians over rounds are compared.
    """
    import numba
    from _previous_kernel import previous_peak_displacement, previous_setup

    from mount_env import ENGINES, PAPER_ENGINE, PAPER_SPACE, DesignSpace, peak_displacement

    designs = PAPER_SPACE.sample(np.random.default_rng(0), batch_size)
    cycle_engine = ENGINES["i4-car"]
    cycle_space = DesignSpace.paper(cycle_engine.n_cylinders)
    cycle_designs = cycle_space.sample(np.random.default_rng(0), batch_size)
    setup = previous_setup(PAPER_ENGINE)
    np.testing.assert_allclose(  # the old path still computes the same D
        previous_peak_displacement(designs[:64], setup),
        peak_displacement(designs[:64]),
        rtol=1e-12,
    )
    candidates = {
        "paper": lambda: peak_displacement(designs),
        "paper_previous": lambda: previous_peak_displacement(designs, setup),
        "cycle_i4_car": lambda: peak_displacement(cycle_designs, cycle_engine, space=cycle_space),
    }

    cpu: dict[str, list[float]] = {name: [] for name in candidates}

    def rounds() -> dict[str, float]:
        for function in candidates.values():
            function()  # warm-up: compilation, caches
        times: dict[str, list[float]] = {name: [] for name in candidates}
        for _ in range(repeats):
            for name, function in candidates.items():
                start, start_cpu = time.perf_counter(), time.thread_time()
                function()
                cpu[name].append(time.thread_time() - start_cpu)
                times[name].append(time.perf_counter() - start)
        return {name: statistics.median(ts) for name, ts in times.items()}

    one = _one_thread(rounds)
    out: dict[str, float] = {
        "paper_1_thread_us_per_design": one["paper"] / batch_size * 1e6,
        "paper_1_thread_cpu_us_per_design": statistics.median(cpu["paper"]) / batch_size * 1e6,
        "paper_previous_kernel_1_thread_us_per_design": one["paper_previous"] / batch_size * 1e6,
        "paper_over_previous_time_ratio": one["paper"] / one["paper_previous"],
        "cycle_i4_car_1_thread_us_per_design": one["cycle_i4_car"] / batch_size * 1e6,
        "cycle_over_paper_time_ratio": one["cycle_i4_car"] / one["paper"],
    }
    threaded = _median_seconds(candidates["paper"], repeats)
    out[f"batch_{batch_size}_numba_designs_per_s"] = batch_size / threaded
    out[f"batch_{batch_size}_numba_1_thread_designs_per_s"] = batch_size / one["paper"]
    out["numba_threads"] = numba.get_num_threads()
    out["numba_thread_speedup"] = one["paper"] / threaded
    # The interpreted kernel (backend="numpy"): the same source without numba, on a small batch.
    small = designs[:32]
    seconds = _median_seconds(lambda: peak_displacement(small, backend="numpy"), 3)
    out["interpreted_kernel_us_per_design"] = seconds / len(small) * 1e6
    return out


def bench_full_evaluation(batch_size: int, repeats: int) -> dict[str, float]:
    """``evaluate`` with every figure (D, P, modes, E, statics, roll angle) on one thread."""
    from mount_env import PAPER_SPACE, evaluate

    designs = PAPER_SPACE.sample(np.random.default_rng(1), batch_size)
    seconds = _one_thread(lambda: _median_seconds(lambda: evaluate(designs), repeats))
    return {"evaluate_everything_1_thread_us_per_design": seconds / batch_size * 1e6}


def bench_gradient(batch_size: int, repeats: int) -> dict[str, float]:
    """Value-and-gradient over value of the same batch (``evaluate(..., gradient=True)`` against
    ``evaluate``), one thread, CPU time: the paper problem (D only, as its objective needs) and
    i4-car (P, modes and statics for its constraints, one engine per row over its scenarios),
    timed in interleaved rounds like :func:`bench_batch`."""
    from mount_env import evaluate, problems

    cases = {}
    for name in ("paper", "i4-car"):
        problem = problems.get(name)
        designs = problem.space.sample(
            np.random.default_rng(2), batch_size // len(problem.scenarios)
        )
        rows = np.repeat(designs, len(problem.scenarios), axis=0)
        engines = list(problem.scenarios) * len(designs)
        engine = engines[0] if len(problem.scenarios) == 1 else engines
        flags = {
            "space": problem.space,
            "with_frequencies": bool(problem.constraints),
            "with_forces": problem.objective_info.needs_forces,
        }
        cases[name] = (rows, engine, flags)
    candidates = {}
    for name, (rows, engine, flags) in cases.items():
        candidates[f"{name}_value"] = lambda r=rows, e=engine, f=flags: evaluate(r, e, **f)
        candidates[f"{name}_gradient"] = lambda r=rows, e=engine, f=flags: evaluate(
            r, e, gradient=True, **f
        )

    def rounds() -> dict[str, float]:
        for function in candidates.values():
            function()  # warm-up: compilation, caches
        cpu: dict[str, list[float]] = {name: [] for name in candidates}
        for _ in range(repeats):
            for name, function in candidates.items():
                start = time.thread_time()
                function()
                cpu[name].append(time.thread_time() - start)
        return {name: statistics.median(ts) for name, ts in cpu.items()}

    one = _one_thread(rounds)
    out: dict[str, float] = {}
    for name, (rows, _, _) in cases.items():
        key = name.replace("-", "_")
        out[f"gradient_{key}_1_thread_cpu_us_per_row"] = one[f"{name}_gradient"] / len(rows) * 1e6
        out[f"value_{key}_1_thread_cpu_us_per_row"] = one[f"{name}_value"] / len(rows) * 1e6
        out[f"gradient_over_value_time_ratio_{key}"] = (
            one[f"{name}_gradient"] / one[f"{name}_value"]
        )
    return out


def _general_peak(design: np.ndarray) -> float:
    """``peak_displacement(design)`` as it ran before the one-design path: the general batch
    checks and set-up for a batch of one (kept here as the baseline, like _previous_kernel.py)."""
    from mount_env import PAPER_ENGINE, response

    batch = response._as_batch(design, PAPER_ENGINE, None)
    backend = response._resolve_backend(None)
    peak = response._evaluate_batch(batch, PAPER_ENGINE, False, False, backend).peak_m
    return float(peak[0])


def _general_evaluate(design: np.ndarray):
    """``evaluate(design)`` through the general path (the baseline of the one-design path)."""
    from mount_env import PAPER_ENGINE, response

    batch = response._as_batch(design, PAPER_ENGINE, None)
    backend = response._resolve_backend(None)
    return response._evaluate_batch(batch, PAPER_ENGINE, True, True, backend)


def bench_single(calls: int, repeats: int) -> dict[str, float]:
    """One design per call, the way an optimiser or an environment asks, against the general
    path it took before, and a single ``EngineMount-v0`` reset+step against the same step through
    the general path (``env.unwrapped._general_step``); timed in interleaved rounds.

    Each figure is given as wall time and as CPU time of this thread (``time.thread_time``): on
    a shared machine the wall time includes the time the process waited for a core, the CPU time
    does not, so the CPU figures (and the ratios) move less with the load.
    """
    import gymnasium as gym

    from mount_env import PAPER_DESIGNS, evaluate, peak_displacement

    design = np.array(PAPER_DESIGNS["paper-run-1"])
    assert peak_displacement(design) == _general_peak(design)  # the same bits, by either path
    env = gym.make("mount_env/EngineMount-v0")
    env.reset(seed=0)
    action = env.action_space.sample()
    # The baseline: the same environment through the general step (a batch of one through
    # Problem.evaluate and evaluate, every figure), as every step ran before the fast step.
    general_env = gym.make("mount_env/EngineMount-v0")
    general_env.unwrapped._general_step = True
    general_env.reset(seed=0)
    fast_step, general_step = env.step(action), general_env.step(action)
    assert fast_step[1] == general_step[1]  # the same reward (tests/test_envs_fast.py: all bits)
    assert fast_step[4]["natural_frequencies_hz"].tobytes() == (
        general_step[4]["natural_frequencies_hz"].tobytes()
    )

    def reset_step() -> None:
        env.reset()
        env.step(action)

    def general_reset_step() -> None:
        general_env.reset()
        general_env.step(action)

    candidates = {
        "one_design": lambda: peak_displacement(design),
        "one_design_general_path": lambda: _general_peak(design),
        "evaluate_one": lambda: evaluate(design),
        "evaluate_one_general_path": lambda: _general_evaluate(design),
        "env_reset_step": reset_step,
        "env_reset_step_general_path": general_reset_step,
    }
    weights = {
        "evaluate_one": 0.25,
        "evaluate_one_general_path": 0.25,
        "env_reset_step": 0.2,
        "env_reset_step_general_path": 0.1,
    }
    wall: dict[str, list[float]] = {name: [] for name in candidates}
    cpu: dict[str, list[float]] = {name: [] for name in candidates}
    for function in candidates.values():
        for _ in range(20):
            function()  # warm-up: compilation, caches
    for _ in range(repeats):
        for name, function in candidates.items():
            n = max(1, int(calls * weights.get(name, 1.0)))
            start, start_cpu = time.perf_counter(), time.thread_time()
            for _ in range(n):
                function()
            cpu[name].append((time.thread_time() - start_cpu) / n)
            wall[name].append((time.perf_counter() - start) / n)
    env.close()
    general_env.close()
    out: dict[str, float] = {}
    for name in candidates:
        out[f"{name}_us_per_call"] = statistics.median(wall[name]) * 1e6
        out[f"{name}_cpu_us_per_call"] = statistics.median(cpu[name]) * 1e6
    out["single_design_numba_us_per_call"] = out["one_design_us_per_call"]  # the old key
    for name in ("one_design", "evaluate_one", "env_reset_step"):
        out[f"{name}_over_general_path_time_ratio"] = (
            out[f"{name}_cpu_us_per_call"] / out[f"{name}_general_path_cpu_us_per_call"]
        )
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


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        formatter_class=HelpFormatter, description=__doc__.split("\n")[0]
    )
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    _record.add_arguments(parser)
    args = parser.parse_args(argv)
    repeats = 3 if args.quick else 15
    result: dict[str, object] = {"provenance": _record.start(), "quick": args.quick}
    result.update(bench_batch(4096, repeats))
    result.update(bench_full_evaluation(4096, max(3, repeats // 3)))
    result.update(bench_gradient(1024, max(3, repeats // 3)))
    result.update(bench_single(200 if args.quick else 2000, repeats))
    result["one_design_over_batched_time_ratio"] = (
        result["one_design_cpu_us_per_call"] / result["paper_1_thread_cpu_us_per_design"]
    )
    result.update(bench_harmonic_vs_rk45(repeats, result["batch_4096_numba_designs_per_s"]))
    result.update(bench_vector_env(1024, 200 if args.quick else 2000, repeats))
    print(json.dumps(result, indent=2))
    print(f"(measured on {_record.machine_line(result['provenance'])})", file=sys.stderr)
    for path in _record.write(result, "last_run", args):
        print(f"(written to {path})", file=sys.stderr)


if __name__ == "__main__":
    main()

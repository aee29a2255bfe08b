"""rl-zoo3 training speed with the shipped hyperparameters: the batched adapter against DummyVecEnv.

    .venv/bin/python benchmarks/bench_zoo.py [--quick] [--algo ppo sac] [--env-id ID]
                                             [--update] [--output PATH]

Each case is rl-zoo3's ``train`` (what ``python -m rl_zoo3.train`` runs; here in this process,
after one untimed warm-up run per VecEnv, so that imports and first calls are not timed) with the
shipped file (``mount_env/hyperparams/<algo>.yml``: its n_envs and every other setting), run twice
in turn within each repeat so that both see the same machine load: with ``vec_env_wrapper:
mount_env.sb3.batched`` (one batched call per step) and without it (rl-zoo3's own DummyVecEnv of
single environments); ``shipped_vec_env_wrapper`` says which of the two the shipped entry is.
The figure is the environment steps per second of wall time in the model's ``learn`` (gradient
updates included; set-up and saving excluded); a row gives the median over the repeats.
Torch and numba run on one thread each (``--num-threads 1``, ``numba.set_num_threads(1)``): one
core per training run, as on a shared machine.
Prints a markdown table and writes the JSON, with the machine, versions, date and load, to
``--output`` or out/benchmarks/last_zoo_run.json (git-ignored); ``--update`` also replaces the
committed benchmarks/last_zoo_run.json.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numba
import yaml

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # for _record
import _record

from mount_env import hyperparams
from mount_env._help import HelpFormatter
from mount_env.envs import ENV_IDS

IMPLEMENTATIONS = ("adapter", "dummy")
STEPS = {"ppo": 8192, "sac": 1200}
"""Training steps per run: 8 PPO rollouts of the shipped 16 × 64; for SAC, its 1000 random
steps (learning_starts) and 200 with one gradient step per transition (the shipped 3e4 steps
are nearly all of the second kind, so the whole run is slower than this figure)."""
QUICK_STEPS = {"ppo": 2048, "sac": 1100}
WARM_UP_STEPS = 1024


def conf_file(algo: str, env_id: str, implementation: str, folder: Path) -> str:
    """The shipped file's entries, with ``vec_env_wrapper: mount_env.sb3.batched`` for the
    adapter and without it for DummyVecEnv, as a file of its own.

    Files, not the module ``mount_env.hyperparams.<algo>``: rl-zoo3 changes the dict it reads in
    place (schedules for learning rates), and the runs share this process.
    """
    entries = hyperparams.load(algo)
    entries[env_id].pop("vec_env_wrapper", None)
    if implementation == "adapter":
        entries[env_id]["vec_env_wrapper"] = "mount_env.sb3.batched"
    path = folder / f"{algo}_{implementation}.yml"
    path.write_text(yaml.safe_dump(entries), encoding="utf-8")
    return str(path)


def run(algo: str, env_id: str, implementation: str, steps: int, folder: Path) -> dict[str, Any]:
    """One ``rl_zoo3.train`` run in this process (its command-line entry point, ``sys.argv`` set
    to the command): the environment steps per second of its ``learn`` and its wall time."""
    from rl_zoo3.exp_manager import ExperimentManager
    from rl_zoo3.train import train

    conf = conf_file(algo, env_id, implementation, folder)
    argv = ["rl_zoo3.train", "--algo", algo, "--env", env_id, "--gym-packages", "mount_env"]
    argv += ["--conf-file", conf, "-n", str(steps), "--seed", "0", "--num-threads", "1"]
    argv += ["-f", str(folder / "logs"), "--eval-freq", "-1"]
    timed: dict[str, float] = {}
    learn = ExperimentManager.learn

    def timed_learn(self: ExperimentManager, model: Any) -> None:
        start = time.perf_counter()
        learn(self, model)
        timed["learn_s"] = time.perf_counter() - start
        timed["steps"] = model.num_timesteps

    saved = sys.argv
    sys.argv, ExperimentManager.learn = argv, timed_learn
    start = time.perf_counter()
    try:
        with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            train()
    finally:
        sys.argv, ExperimentManager.learn = saved, learn
    wall = time.perf_counter() - start
    return {"steps_per_s": timed["steps"] / timed["learn_s"], "run_wall_s": wall}


def bench(algos: list[str], env_id: str, steps: dict[str, int], repeats: int) -> list[dict]:
    runs: dict[tuple[str, str], list[dict[str, Any]]] = {
        (a, i): [] for a in algos for i in IMPLEMENTATIONS
    }
    with tempfile.TemporaryDirectory() as tmp:
        for impl in IMPLEMENTATIONS:  # untimed warm-up: imports, numba's first calls, torch
            run("ppo", env_id, impl, WARM_UP_STEPS, Path(tmp))
        for _ in range(repeats):
            for algo in algos:
                for impl in IMPLEMENTATIONS:
                    runs[algo, impl].append(run(algo, env_id, impl, steps[algo], Path(tmp)))
    rows = []
    for algo in algos:
        entry = hyperparams.load(algo)[env_id]
        row: dict[str, Any] = {
            "algo": algo,
            "n_envs": entry["n_envs"],
            "steps": steps[algo],
            "shipped_vec_env_wrapper": entry.get("vec_env_wrapper"),
        }
        for impl in IMPLEMENTATIONS:
            for key in runs[algo, impl][0]:
                row[f"{impl}_{key}"] = statistics.median(r[key] for r in runs[algo, impl])
        row["adapter_over_dummy_speed_ratio"] = (
            row["adapter_steps_per_s"] / row["dummy_steps_per_s"]
        )
        rows.append(row)
    return rows


def markdown(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| algo | n_envs | steps | adapter steps/s | DummyVecEnv steps/s | adapter / DummyVecEnv |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['algo']} | {r['n_envs']} | {r['steps']} | {r['adapter_steps_per_s']:,.0f} "
            f"| {r['dummy_steps_per_s']:,.0f} | **{r['adapter_over_dummy_speed_ratio']:.2f}** |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        formatter_class=HelpFormatter, description=__doc__.split("\n")[0]
    )
    parser.add_argument("--quick", action="store_true", help="shorter runs, one repeat")
    parser.add_argument(
        "--algo", nargs="+", default=list(hyperparams.ALGORITHMS), help="shipped algorithms"
    )
    parser.add_argument("--env-id", default="mount_env/EngineMount-v0", help="a mount_env id")
    parser.add_argument("--repeats", type=int, default=None, help="repeats (2; --quick: 1)")
    _record.add_arguments(parser)
    args = parser.parse_args(argv)
    bad = [a for a in args.algo if a not in hyperparams.ALGORITHMS]
    if bad:
        parser.error(f"--algo must be among {list(hyperparams.ALGORITHMS)}, got {bad[0]!r}")
    if args.env_id not in ENV_IDS:
        parser.error(f"--env-id must be one of {list(ENV_IDS)}, got {args.env_id!r}")
    repeats = args.repeats if args.repeats is not None else (1 if args.quick else 2)
    if repeats < 1:
        parser.error(f"--repeats must be an integer >= 1, got {repeats}")
    steps = QUICK_STEPS if args.quick else STEPS
    numba.set_num_threads(1)
    result: dict[str, Any] = {
        "provenance": _record.start(),
        "threads": {"torch": 1, "numba": 1},
        "quick": args.quick,
        "env_id": args.env_id,
        "repeats": repeats,
        "rows": bench(args.algo, args.env_id, steps, repeats),
    }
    print(f"Measured on {_record.machine_line(result['provenance'])}:\n")
    print(markdown(result["rows"]))
    for path in _record.write(result, "last_zoo_run", args):
        print(f"\n(written to {path})")


if __name__ == "__main__":
    main()

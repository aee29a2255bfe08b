"""Tune PPO or SAC for an RL family with rl-zoo3's optuna search, in the open (issue 28).

    python experiments/tune_rl.py --algo ppo [--family cars] [--trials 16] [--steps 50000]
        [--evaluations 2] [--episodes 48] [--storage out/tune/ppo-cars.log] [--seed 0]
    python experiments/tune_rl.py --algo ppo --report [--storage …] [--record results/rl-tuning]

This is ``python -m rl_zoo3.train --optimize`` on ``EngineMountRandomized-v0`` with the family's
environment arguments (its members, its training ranges, the reward of the shipped zoo entry) and
the shipped ``mount_env/hyperparams/<algo>.yml`` as the defaults that every trial starts from:
the script prints the exact rl-zoo3 command it runs. It changes three things, all printed:

- **A cost cap.** rl-zoo3's samplers reach settings whose cost at this budget is out of scale
  for two shared cores (PPO with 4-sample minibatches and 20 epochs makes >10⁵ gradient steps in
  5·10⁴ environment steps; SAC with 2048-sample batches on a 400×300 network). A trial whose
  gradient work exceeds :data:`CAPS` is pruned before it trains (optuna records it as pruned,
  with its parameters), so the search spends its budget where a shipped setting can live.
- **The search spaces gain** PPO's ``log_std_init`` (:data:`LOG_STD_INIT`) and SAC's starting
  entropy coefficient (:data:`ENT_COEF_INIT`); SAC takes one gradient step per transition (its
  sampler's ``gradient_steps = train_freq`` assumes one sub-environment); and the untuned
  shipped entry is each study's first trial (:data:`SHIPPED_START`).
- **The training signal is checked first** (:func:`mount_env.training_signal.check_signal`): the
  rollout rewards of the environment as the trials build it (the shipped ``normalize`` included)
  must vary and be at most :data:`~mount_env.training_signal.MAX_CLIPPED_SHARE` clipped, or the
  script refuses to tune.

Trials are not seeded (rl-zoo3 builds every trial's model with ``seed=None``); ``--seed`` seeds
the sampler. The study lives in an optuna journal (``--storage``, one JSON line per event), so a
run interrupted by a session's end resumes: ``--trials`` counts the study's finished and pruned
trials, not this process's. ``--report`` prints the study's trials and the best one's settings
in the zoo file's keys; ``--report --record results/rl-tuning`` writes the committed tuning
record there (a page per study and a copy of its journal).
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from mount_env._help import HelpFormatter
from mount_env.benchmark.rl_baselines import ENV_ID, FAMILIES, TRAIN_RANGES
from mount_env.envs import EngineRanges

ALGORITHMS = ("ppo", "sac")

CAPS: Mapping[str, int] = {"ppo": 10_000, "sac": 4_000_000}
"""The cost cap of a trial at its budget: for PPO the number of minibatch gradient steps
(n_epochs × minibatches per rollout × rollouts), for SAC the samples its gradient steps process
(gradient steps × batch size). The shipped untuned PPO made 3 900 minibatch steps in 10⁵ steps.
For SAC, with :func:`capped`'s one gradient step per transition, 15 000 steps are 15 000 gradient
steps, and the cap admits batches up to 256 (a first trial with 512-sample batches on the
400×300 network took over 5 minutes here)."""


LOG_STD_INIT = (-3.0, 0.0)
"""The policy's ``log_std_init``, added to both search spaces. rl-zoo3's samplers leave it at
SB3's default: PPO's 0 (σ = 1 in the [−1, 1] action box, most actions on its faces), and a first
study in that space rewarded trials for barely moving (the best one, learning rate 1.9·10⁻⁵ and
two rollouts of 32 768 steps, scored what the untrained network's box centre scores); SAC's −3
(σ ≈ 0.05: after its random warm-up, its actions stay near the box centre, and SAC studies
without it scored every trial within 0.03 of the centre). The shipped PPO start has −1
(σ ≈ 0.37), the shipped SAC start SB3's −3."""

ENT_COEF_INIT = (1e-4, 1.0)
"""SAC's starting entropy coefficient (``ent_coef="auto_<x>"``), added to rl-zoo3's SAC search
space, which leaves SB3's ``"auto"`` (starting at 1). Adam moves log α by about the learning
rate per gradient step, so α falls slowly from where it starts; from 1 the entropy bonus of a
31–42-dimensional action swamps rewards whose spread over random designs is 0.08
(``reward="normalized"``), and first studies in rl-zoo3's space (at its 1/4 gradient step per
transition) scored every trial at the box centre's value (0.26–0.29)."""

SHIPPED_START: Mapping[str, Mapping[str, Any]] = {
    "ppo": {
        "batch_size_pow": 8,
        "n_steps_pow": 6,
        "one_minus_gamma": 0.01,
        "one_minus_gae_lambda": 0.05,
        "learning_rate": 1e-3,
        "ent_coef": 1e-8,
        "clip_range": 0.2,
        "n_epochs": 10,
        "max_grad_norm": 0.5,
        "net_arch": "small",
        "activation_fn": "tanh",
        "log_std_init": -1.0,
    },
    "sac": {
        "one_minus_gamma": 0.01,
        "batch_size_pow": 8,
        "learning_rate": 3e-4,
        "train_freq": 1,
        "tau": 0.005,
        "net_arch": "small",
        "ent_coef_init": 1.0,
        "log_std_init": -3.0,
    },
}
"""The untuned shipped entries in the samplers' parameters, enqueued as each study's first trial
so that the search is measured against them (gamma and gae_lambda play no role in one-step
episodes; ent_coef 0 is PPO's sampler floor, 1e-8)."""


def family_env_kwargs(family: str, reward: str) -> dict[str, Any]:
    """The environment arguments of a family's training engines, as rl-zoo3's ``--env-kwargs``
    takes them (plain literals: the ranges as a mapping of :class:`EngineRanges` fields)."""
    members = FAMILIES[family]
    kwargs: dict[str, Any] = (
        {"problem": members[0]} if len(members) == 1 else {"problems": list(members)}
    )
    kwargs["ranges"] = {name: tuple(getattr(TRAIN_RANGES, name)) for name in EngineRanges.names()}
    kwargs["reward"] = reward
    return kwargs


def zoo_argv(args: argparse.Namespace, env_kwargs: Mapping[str, Any]) -> list[str]:
    """The rl-zoo3 command line of this tuning run (without ``python -m rl_zoo3.train``)."""
    argv = [
        "--algo", args.algo,
        "--env", ENV_ID,
        "--gym-packages", "mount_env",
        "--conf-file", f"mount_env.hyperparams.{args.algo}",
        "-optimize",
        "--max-total-trials", str(args.trials),
        "--n-timesteps", str(args.steps),
        "--n-evaluations", str(args.evaluations),
        "--eval-episodes", str(args.episodes),
        "--sampler", "tpe",
        "--pruner", "median",
        "--n-startup-trials", str(args.startup),
        "--storage", str(args.storage),
        "--study-name", args.study,
        "--seed", str(args.seed),
        "--device", "cpu",
        "--no-optim-plots",
        "-f", str(args.logs),
        "--env-kwargs",
    ]  # fmt: skip
    argv += [f"{key}:{value!r}" for key, value in env_kwargs.items()]
    return argv


def trial_cost(algo: str, params: Mapping[str, Any], steps: int, n_envs: int) -> int:
    """The gradient work :data:`CAPS` bounds, for rl-zoo3's converted trial parameters."""
    if algo == "ppo":
        rollout = int(params["n_steps"]) * n_envs
        minibatches = math.ceil(rollout / int(params["batch_size"]))
        return int(params["n_epochs"]) * minibatches * math.ceil(steps / rollout)
    gradient_steps = (steps / n_envs) * int(params["gradient_steps"]) / int(params["train_freq"])
    return int(gradient_steps * int(params["batch_size"]))


def capped(algo: str, sampler: Callable[..., dict[str, Any]], steps: int) -> Callable[..., Any]:
    """rl-zoo3's sampler for ``algo``, pruning a trial whose :func:`trial_cost` passes the cap."""
    import optuna

    def sample(trial: Any, n_actions: int, n_envs: int, additional: dict) -> dict[str, Any]:
        params = sampler(trial, n_actions, n_envs, additional)
        # the Gaussian's starting width: see LOG_STD_INIT
        params.setdefault("policy_kwargs", {})["log_std_init"] = trial.suggest_float(
            "log_std_init", *LOG_STD_INIT
        )
        if algo == "sac":
            # rl-zoo3 sets gradient_steps = train_freq, "update to data ratio of 1, for
            # n_envs=1" (its comment): on n_envs sub-environments that is 1/n_envs gradient step
            # per transition; restore the ratio of 1 it means, as the shipped entry has it
            params["gradient_steps"] = int(params["train_freq"]) * n_envs
            # the entropy coefficient's starting value: see ENT_COEF_INIT
            params["ent_coef"] = (
                f"auto_{trial.suggest_float('ent_coef_init', *ENT_COEF_INIT, log=True):.3g}"
            )
        cost = trial_cost(algo, params, steps, n_envs)
        trial.set_user_attr("cost", cost)
        if cost > CAPS[algo]:
            raise optuna.TrialPruned(f"cost {cost} > cap {CAPS[algo]} before training")
        return params

    return sample


def shipped_reward(algo: str) -> str:
    from mount_env.benchmark.rl_baselines import zoo_hyperparameters

    return str(zoo_hyperparameters(algo).get("env_kwargs", {}).get("reward", "value"))


def check_shipped_signal(algo: str, env_kwargs: Mapping[str, Any]) -> None:
    """Refuse to tune on a training signal that collapses (SignalError, exit 2)."""
    from mount_env.benchmark.rl_baselines import zoo_hyperparameters
    from mount_env.training_signal import check_zoo_signal

    report = check_zoo_signal(ENV_ID, zoo_hyperparameters(algo), env_kwargs, seed=0)
    print(f"training signal: {report.summary()}", flush=True)


def _load(storage: Path, study: str) -> Any:
    import optuna

    if not Path(storage).is_file():
        raise SystemExit(f"error: --storage {storage}: no such study journal")
    backend = optuna.storages.journal.JournalFileBackend(str(storage))
    return optuna.load_study(study_name=study, storage=optuna.storages.JournalStorage(backend))


def zoo_entry(algo: str, params: Mapping[str, Any], n_envs: int = 4) -> dict[str, Any]:
    """A trial's sampled parameters as the zoo file's keys (rl-zoo3's own converter), with
    ``policy_kwargs`` written as the string rl-zoo3 evaluates."""
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER

    params = dict(params)
    log_std = params.pop("log_std_init", None)
    ent_init = params.pop("ent_coef_init", None)
    entry = HYPERPARAMS_CONVERTER[algo](params)
    kwargs = entry.pop("policy_kwargs", {})
    if log_std is not None:
        kwargs["log_std_init"] = log_std
    if ent_init is not None:
        entry["ent_coef"] = f"auto_{ent_init:.3g}"
    if algo == "sac":  # as capped() trains it: one gradient step per transition
        entry["gradient_steps"] = int(entry["train_freq"]) * int(n_envs)
    parts = []
    for key, value in kwargs.items():
        if isinstance(value, type):
            parts.append(f"{key}=nn.{value.__name__}")
        elif isinstance(value, dict):
            inner = ", ".join(f"{k}={v!r}" for k, v in value.items())
            parts.append(f"{key}=dict({inner})")
        else:
            parts.append(f"{key}={value!r}")
    entry["policy_kwargs"] = f"dict({', '.join(parts)})"
    return entry


def enqueue_shipped(args: argparse.Namespace) -> None:
    """Create the study and enqueue :data:`SHIPPED_START` as its first trial (once)."""
    import optuna

    if args.algo not in SHIPPED_START:
        return
    Path(args.storage).parent.mkdir(parents=True, exist_ok=True)
    backend = optuna.storages.journal.JournalFileBackend(str(args.storage))
    study = optuna.create_study(
        storage=optuna.storages.JournalStorage(backend),
        study_name=args.study,
        load_if_exists=True,
        direction="maximize",
    )
    if not study.trials:
        study.enqueue_trial(dict(SHIPPED_START[args.algo]), user_attrs={"shipped": True})


def _last(trial: Any) -> float:
    """A trial's value, or a pruned one's last intermediate value."""
    if trial.value is not None:
        return float(trial.value)
    return float(trial.intermediate_values[max(trial.intermediate_values)])


def _zoo_command(command: str | None) -> str:
    """The rl-zoo3 command line a recorded ``tune_rl.py`` command ran (its flags re-parsed)."""
    if not command or "tune_rl.py" not in command:
        return "?"
    words = shlex.split(command)
    start = next(i for i, w in enumerate(words) if w.endswith("tune_rl.py")) + 1
    args = parse_args(words[start:])
    kwargs = family_env_kwargs(args.family, shipped_reward(args.algo))
    return "python -m rl_zoo3.train " + shlex.join(zoo_argv(args, kwargs))


def report(
    storage: Path, study: str, algo: str, record: Path | None = None, close: bool = False
) -> int:
    """Print the study (its trials by state, the command, every trained trial) and, with
    ``record``, write ``record/<study>.md`` and a copy of the journal there. ``close`` marks the
    trials a stopped run left running as failed (user attribute ``interrupted``): only when no
    tuning process is running."""
    loaded = _load(storage, study)
    if close:
        from optuna.trial import TrialState

        for trial in loaded.get_trials(states=(TrialState.RUNNING,)):
            loaded._storage.set_trial_user_attr(trial._trial_id, "interrupted", True)
            loaded._storage.set_trial_state_values(trial._trial_id, TrialState.FAIL)
        loaded = _load(storage, study)
    capped_out = sum(
        t.state.name == "PRUNED" and t.user_attrs.get("cost", 0) > CAPS[algo] for t in loaded.trials
    )
    states: dict[str, int] = {}
    for trial in loaded.trials:
        states[trial.state.name] = states.get(trial.state.name, 0) + 1
    trained = [
        t
        for t in loaded.trials
        if t.state.name == "COMPLETE" or (t.state.name == "PRUNED" and t.intermediate_values)
    ]
    trained.sort(key=lambda t: (t.state.name != "COMPLETE", -_last(t)))
    done = [t for t in trained if t.state.name == "COMPLETE"]
    lines = [
        f"# rl-zoo3 tuning: {algo.upper()} on the `{study.split('-', 1)[1]}` family",
        "",
        f"- study `{study}`: {len(loaded.trials)} trials, "
        + ", ".join(f"{n} {k.lower()}" for k, n in sorted(states.items()))
        + (
            f" ({sum(bool(t.user_attrs.get('interrupted')) for t in loaded.trials)} failed: "
            "interrupted when the tuning's time was up)"
            if any(t.user_attrs.get("interrupted") for t in loaded.trials)
            else ""
        ),
        f"- command: `{loaded.user_attrs.get('command')}`",
        f"- the rl-zoo3 command it ran: `{_zoo_command(loaded.user_attrs.get('command'))}`",
        f"- pruned: {capped_out} by the cost cap before training, "
        f"{sum(t.state.name == 'PRUNED' for t in loaded.trials) - capped_out} by the median "
        "pruner at an evaluation",
        f"- a trial whose gradient work passed {CAPS[algo]} was pruned before training "
        "(`experiments/tune_rl.py`'s cost cap); each trained trial was scored by rl-zoo3's "
        "evaluation callback: the mean reward of the deterministic policy on the evaluation "
        "episodes, one fresh engine each, at its last evaluation",
        "",
        "Every trial that trained (the pruned ones at their last evaluation):",
        "",
        "| trial | state | value (mean eval reward) | wall time | parameters |",
        "|---:|---|---:|---:|---|",
    ]
    for trial in trained:
        wall = (trial.datetime_complete - trial.datetime_start).total_seconds()
        lines.append(
            f"| {trial.number} | {trial.state.name.lower()} | {_last(trial):.4f} | {wall:.0f} s "
            f"| `{trial.params}` |"
        )
    if done:
        best = zoo_entry(algo, done[0].params)
        lines += ["", f"Best trial {done[0].number}, as zoo-file keys:", "", "```yaml"]
        lines += [f"{key}: {value!r}" for key, value in best.items()] + ["```"]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if record is not None:
        import shutil

        from mount_env.benchmark import provenance

        record.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(storage, record / f"{study}.log")
        prov = provenance.collect()
        (record / f"{study}.md").write_text(text + "\n" + provenance.markdown(prov), "utf-8")
    return 0


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=HelpFormatter
    )
    parser.add_argument("--algo", choices=ALGORITHMS, required=True, help="ppo or sac (no default)")
    parser.add_argument("--family", choices=list(FAMILIES), default="cars", help="the family")
    parser.add_argument("--trials", type=int, default=16, help="trials in the study (all runs)")
    parser.add_argument(
        "--steps",
        type=int,
        default=None,
        help="environment steps per trial (None: ppo 50000, sac 15000)",
    )
    parser.add_argument("--evaluations", type=int, default=2, help="evaluations per trial")
    parser.add_argument("--episodes", type=int, default=48, help="engines per evaluation")
    parser.add_argument("--startup", type=int, default=6, help="random trials before TPE")
    parser.add_argument("--seed", type=int, default=0, help="the sampler's seed")
    parser.add_argument(
        "--storage",
        type=Path,
        default=None,
        help="the optuna journal (None: out/tune/ALGO-FAMILY.log)",
    )
    parser.add_argument(
        "--logs", type=Path, default=Path("out/tune/logs"), help="rl-zoo3's log folder"
    )
    parser.add_argument("--report", action="store_true", help="print the study, run nothing")
    parser.add_argument(
        "--record", type=Path, default=None, help="with --report: write the record to this folder"
    )
    parser.add_argument(
        "--close",
        action="store_true",
        help="with --report: mark the trials of a stopped run that are still running as failed",
    )
    args = parser.parse_args(argv)
    if args.steps is None:
        args.steps = {"ppo": 50_000, "sac": 15_000}[args.algo]
    for name in ("trials", "steps", "evaluations", "episodes", "startup"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    args.study = f"{args.algo}-{args.family}"
    if args.storage is None:
        args.storage = Path("out/tune") / f"{args.study}.log"
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    if args.report:
        return report(args.storage, args.study, args.algo, args.record, args.close)
    env_kwargs = family_env_kwargs(args.family, shipped_reward(args.algo))
    check_shipped_signal(args.algo, env_kwargs)
    import torch
    from rl_zoo3 import hyperparams_opt
    from rl_zoo3.train import train

    torch.set_num_threads(1)
    hyperparams_opt.HYPERPARAMS_SAMPLER[args.algo] = capped(
        args.algo, hyperparams_opt.HYPERPARAMS_SAMPLER[args.algo], args.steps
    )
    argv_zoo = zoo_argv(args, env_kwargs)
    enqueue_shipped(args)
    print("python -m rl_zoo3.train " + shlex.join(argv_zoo), flush=True)
    print(f"with trials pruned before training above cost {CAPS[args.algo]}", flush=True)
    sys.argv = ["rl_zoo3.train", *argv_zoo]
    train()
    return report(args.storage, args.study, args.algo)


if __name__ == "__main__":
    sys.exit(main())

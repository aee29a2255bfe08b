"""The rl-zoo3 hyperparameter files (mount_env/hyperparams/) train out of the box (issue 14).

The file checks run without rl-zoo3: every entry names a registered id, every key is rl-zoo3's
own or an argument of the SB3 constructor, and the entries build a model. The training runs
(the manual's command, docs/environments.md, as a subprocess) skip when rl-zoo3 is absent.
"""

from __future__ import annotations

import fnmatch
import importlib.util
import inspect
import json
import re
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import pytest

yaml = pytest.importorskip("yaml")

import stable_baselines3 as sb3  # noqa: E402
from stable_baselines3.common.monitor import load_results  # noqa: E402
from stable_baselines3.common.vec_env import VecNormalize  # noqa: E402

import mount_env  # noqa: E402, F401  (registers the environments)
from mount_env import hyperparams as zoo  # noqa: E402
from mount_env import problems  # noqa: E402
from mount_env.envs import ENV_IDS  # noqa: E402
from mount_env.sb3 import MountVecEnv, make_vec_env  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ALGORITHMS: dict[str, type] = {"ppo": sb3.PPO, "sac": sb3.SAC}
ZOO_KEYS = {"n_envs", "n_timesteps", "normalize", "env_kwargs", "vec_env_wrapper"}
"""The keys rl-zoo3 reads itself; every other key goes to the SB3 constructor."""

ENTRIES = [(algo, env_id) for algo in zoo.ALGORITHMS for env_id in ENV_IDS]
needs_zoo = pytest.mark.skipif(
    importlib.util.find_spec("rl_zoo3") is None, reason="rl-zoo3 is not installed"
)


def _entry(algo: str, env_id: str) -> dict[str, Any]:
    return zoo.load(algo)[env_id]


def _policy_kwargs(entry: dict[str, Any]) -> dict[str, Any]:
    """``policy_kwargs`` as rl-zoo3 reads it: a string is evaluated as Python."""
    value = entry.get("policy_kwargs", {})
    from torch import nn

    namespace = {"__builtins__": {}, "dict": dict, "nn": nn}  # rl-zoo3 has torch's nn in scope
    return eval(value, namespace) if isinstance(value, str) else value


def _sb3_kwargs(entry: dict[str, Any]) -> dict[str, Any]:
    kwargs = {key: value for key, value in entry.items() if key not in ZOO_KEYS}
    kwargs["policy_kwargs"] = _policy_kwargs(entry)
    return kwargs


def test_the_algorithms_are_the_yaml_files_and_cover_every_environment_id():
    files = {p.stem for p in (ROOT / "mount_env" / "hyperparams").glob("*.yml")}
    assert files == set(zoo.ALGORITHMS) == set(ALGORITHMS)
    for algo in zoo.ALGORITHMS:
        assert set(zoo.load(algo)) == set(ENV_IDS)
        assert all(env_id in gym.registry for env_id in zoo.load(algo))


def test_the_files_are_package_data_so_that_pip_install_ships_them():
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    patterns = pyproject["tool"]["setuptools"]["package-data"]["mount_env"]
    for algo in zoo.ALGORITHMS:
        assert any(fnmatch.fnmatch(f"hyperparams/{algo}.yml", p) for p in patterns)
        assert zoo.path(algo) == ROOT / "mount_env" / "hyperparams" / f"{algo}.yml"


BATCHED = {"ppo": set(ENV_IDS), "sac": {"mount_env/EngineMountRandomized-v0"}}
"""The entries that ship ``vec_env_wrapper: mount_env.sb3.batched``: every PPO one; SAC only on
the family, whose every step is a reset that draws a new engine (on the fixed problems SAC's
gradient step per transition, not the environment, sets its speed: benchmarks/bench_zoo.py,
×1.0); the RL table trains it on the adapter (rl_baselines.train_sb3) and tunes it so."""


@pytest.mark.parametrize("algo", list(BATCHED))
def test_the_batched_adapter_is_shipped_where_it_pays(algo):
    wrapped = {i for i, e in zoo.load(algo).items() if "vec_env_wrapper" in e}
    assert wrapped == BATCHED[algo]
    for env_id in wrapped:
        assert zoo.load(algo)[env_id]["vec_env_wrapper"] == "mount_env.sb3.batched"


@needs_zoo
def test_rl_zoo3_resolves_the_shipped_vec_env_wrapper_to_batched():
    from rl_zoo3.utils import get_wrapper_class

    entry = _entry("ppo", "mount_env/EngineMount-v0")
    wrapper = get_wrapper_class(entry, "vec_env_wrapper")
    venv = make_vec_env("mount_env/EngineMount-v0", 1, seed=0)
    # rl-zoo3 wraps the callable in its own closure: it must reach batched, which refuses this
    # VecMonitor (not the zoo's DummyVecEnv) by its name
    with pytest.raises(ValueError, match=r"^batched .*VecMonitor"):
        wrapper(venv)
    venv.close()


def test_the_modules_hold_the_yaml_entries_for_conf_file_by_module_name():
    from mount_env.hyperparams import ppo, sac

    for algo, module in (("ppo", ppo), ("sac", sac)):
        assert module.hyperparams == yaml.safe_load(zoo.path(algo).read_text(encoding="utf-8"))
    assert zoo.load("ppo") is not zoo.load("ppo")  # fresh: rl-zoo3 deletes keys from its copy


@pytest.mark.parametrize("algo", ["td3", "PPO", None])
def test_another_algorithm_is_refused_naming_the_allowed_ones(algo):
    message = re.escape(f"algo must be one of ['ppo', 'sac'], got {algo!r}")
    with pytest.raises(ValueError, match=message):
        zoo.load(algo)
    with pytest.raises(ValueError, match=message):
        zoo.path(algo)


@pytest.mark.parametrize(("algo", "env_id"), ENTRIES)
def test_every_key_is_rl_zoo3s_or_an_argument_of_the_sb3_constructor(algo, env_id):
    entry, cls = _entry(algo, env_id), ALGORITHMS[algo]
    accepted = set(inspect.signature(cls).parameters)
    assert set(entry) - ZOO_KEYS <= accepted, set(entry) - ZOO_KEYS - accepted
    assert entry["policy"] in cls.policy_aliases
    policy = inspect.signature(cls.policy_aliases[entry["policy"]])
    assert set(_policy_kwargs(entry)) <= set(policy.parameters)
    assert set(entry.get("normalize", {})) <= set(inspect.signature(VecNormalize).parameters)
    n_envs, n_timesteps = entry["n_envs"], entry["n_timesteps"]
    assert isinstance(n_envs, int) and n_envs >= 1
    assert float(n_timesteps) == int(n_timesteps) >= 1


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_ppo_rollouts_split_into_whole_minibatches(env_id):
    entry = _entry("ppo", env_id)
    rollout = entry["n_steps"] * entry["n_envs"]
    assert rollout > 1 and entry["batch_size"] > 1
    assert rollout % entry["batch_size"] == 0, (rollout, entry["batch_size"])


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sac_fills_its_buffer_before_learning_and_keeps_the_whole_run(env_id):
    entry = _entry("sac", env_id)
    assert entry["learning_starts"] < entry["n_timesteps"] <= entry["buffer_size"]


@pytest.mark.parametrize(("algo", "env_id"), ENTRIES)
def test_each_entry_builds_its_environment_and_sb3_model(algo, env_id):
    entry = _entry(algo, env_id)
    env_kwargs = entry.get("env_kwargs", {})
    if "problem" in env_kwargs:
        assert env_kwargs["problem"] in problems.names()
        single = gym.make(env_id, **env_kwargs)
        assert single.unwrapped.problem.name == env_kwargs["problem"]
        single.close()
    venv = make_vec_env(env_id, entry["n_envs"], seed=0, **env_kwargs)
    if "normalize" in entry:
        venv = VecNormalize(venv, **entry["normalize"])
    model = ALGORITHMS[algo](env=venv, seed=0, device="cpu", **_sb3_kwargs(entry))
    assert model.n_envs == entry["n_envs"]
    assert model.learning_rate == entry["learning_rate"]
    venv.close()


def _readme_command() -> list[str]:
    """The manual's rl-zoo3 command (continuation lines joined), ``python`` as this
    interpreter."""
    readme = (ROOT / "docs" / "environments.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```(?:sh|bash)\n(.*?)```", readme, flags=re.DOTALL)
    block = next(b for b in blocks if "rl_zoo3.train" in b).replace("\\\n", " ")
    line = next(line for line in block.splitlines() if "rl_zoo3.train" in line)
    words = shlex.split(line.split("#")[0])
    assert words[:3] == ["python", "-m", "rl_zoo3.train"], words
    return [sys.executable, *words[1:]]


def _train(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    result = subprocess.run(args, capture_output=True, text=True, cwd=cwd, timeout=300)
    assert result.returncode == 0, (result.stdout[-2000:], result.stderr[-3000:])
    return result


_WATCHED = """
import json, runpy, sys
from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3.common.vec_env import VecEnvWrapper

seen = {"envs": [], "model_env": None}


def chain(env):
    names = [type(env).__name__]
    while isinstance(env, VecEnvWrapper):
        env = env.venv
        names.append(type(env).__name__)
    return names


create, learn = ExperimentManager.create_envs, ExperimentManager.learn


def create_envs(self, n_envs, eval_env=False, no_log=False):
    env = create(self, n_envs, eval_env=eval_env, no_log=no_log)
    seen["envs"].append({"eval_env": eval_env, "num_envs": env.num_envs, "chain": chain(env)})
    return env


def watched_learn(self, model):
    learn(self, model)
    seen["model_env"] = chain(model.get_env())


ExperimentManager.create_envs, ExperimentManager.learn = create_envs, watched_learn
sys.argv = ["rl_zoo3.train", *sys.argv[1:]]
runpy.run_module("rl_zoo3.train", run_name="__main__", alter_sys=True)
print("WATCHED " + json.dumps(seen))
"""
"""``python -m rl_zoo3.train`` with its arguments, as it runs, and the VecEnvs it built printed."""


def _watched(command: list[str]) -> list[str]:
    """The command (``python -m rl_zoo3.train ...``) run through ``_WATCHED``."""
    assert command[1:3] == ["-m", "rl_zoo3.train"], command
    return [command[0], "-c", _WATCHED, *command[3:]]


def test_the_readme_shows_the_ppo_command_with_the_shipped_file():
    command = _readme_command()
    conf = command[command.index("--conf-file") + 1]
    assert conf == "mount_env.hyperparams.ppo"
    assert command[command.index("--env") + 1] == "mount_env/EngineMount-v0"
    assert command[command.index("--gym-packages") + 1] == "mount_env"
    # rl-zoo3 logs to ./logs unless -f says otherwise: the manual sends it to git-ignored out/
    assert Path(command[command.index("-f") + 1]).parts[0] == "out"


@needs_zoo
@pytest.mark.timeout(320)
def test_the_readme_command_trains_and_saves_a_model(tmp_path):
    command = _readme_command()
    result = _train(_watched([*command, "-n", "128", "--seed", "0"]), tmp_path)  # its own -f
    # everything it wrote is under its -f folder in out/ (git-ignored), no logs/ beside it
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    run = tmp_path / command[command.index("-f") + 1] / "ppo" / "mount_env-EngineMount-v0_1"
    model = sb3.PPO.load(run / "mount_env-EngineMount-v0.zip", device="cpu")
    assert model.n_envs == 16 and model.n_steps == 64 and model.batch_size == 256
    assert model.num_timesteps == 16 * 64  # one rollout: at least -n 128 steps
    assert (run / "mount_env-EngineMount-v0" / "vecnormalize.pkl").exists()  # normalize: read
    # rl-zoo3 saves the hyperparameters it used, as a python/object OrderedDict (its own file)
    text = (run / "mount_env-EngineMount-v0" / "config.yml").read_text(encoding="utf-8")
    saved = yaml.load(text, Loader=yaml.UnsafeLoader)
    assert dict(saved) == zoo.load("ppo")["mount_env/EngineMount-v0"]
    # the shipped vec_env_wrapper: training and evaluation envs are the batched adapter
    seen = json.loads(result.stdout.split("WATCHED ")[-1])
    batched_chain = ["VecNormalize", "VecMonitor", MountVecEnv.__name__]
    assert seen["model_env"] == batched_chain
    assert sorted(seen["envs"], key=lambda e: e["eval_env"]) == [  # rl-zoo3 makes eval's first
        {"eval_env": False, "num_envs": 16, "chain": batched_chain},
        {"eval_env": True, "num_envs": 1, "chain": batched_chain},
    ]
    # episode statistics: logged, and recorded where rl-zoo3's Monitors would have written them
    assert re.search(r"ep_rew_mean\s*\|\s*-\d", result.stdout)
    assert sorted(p.name for p in run.glob("*monitor.csv")) == ["monitor.csv"]
    episodes = load_results(str(run))
    assert len(episodes) == 16 * 64  # one-step episodes: one per environment step
    assert (episodes["l"] == 1).all() and (episodes["r"] < 0).all()


@needs_zoo
@pytest.mark.slow  # a second rl-zoo3 training run; the manual's PPO command stays in make test
@pytest.mark.timeout(320)
def test_sac_from_the_yaml_path_on_a_problem_given_on_the_command_line(tmp_path):
    args = [sys.executable, "-m", "rl_zoo3.train", "--algo", "sac"]
    args += ["--env", "mount_env/EngineMount-v0", "--gym-packages", "mount_env"]
    args += ["--conf-file", str(zoo.path("sac")), "--env-kwargs", "problem:'i4-car'"]
    _train([*args, "-n", "128", "-f", str(tmp_path), "--seed", "0"], tmp_path)
    model = sb3.SAC.load(
        tmp_path / "sac" / "mount_env-EngineMount-v0_1" / "mount_env-EngineMount-v0.zip",
        device="cpu",
    )
    assert model.action_space.shape == (problems.get("i4-car").dim,)
    assert model.action_space.shape != (22,)  # not the paper's: the command line's problem won
    assert model.n_envs == 4 and model.learning_starts == 1000

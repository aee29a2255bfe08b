"""Nothing the library does moves a user's global state: random generators, thread counts.

Each check runs in a fresh interpreter, so that the import whose side effect is checked is the
first one (an import already done in the test process would hide it).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from importlib.util import find_spec

import pytest

SEEDED = """
import random
import numpy as np

random.seed(12345)
np.random.seed(678)
before = random.getstate(), np.random.get_state()


def check(what):
    after = random.getstate(), np.random.get_state()
    assert after[0] == before[0], f"{what} moved Python's random state"
    assert all(
        np.array_equal(a, b) for a, b in zip(after[1], before[1], strict=True)
    ), f"{what} moved numpy's legacy global state"
"""


def run_fresh(code: str, **env: str) -> None:
    """Run ``code`` in a new interpreter with this ``PYTHONPATH``; fail with its stderr."""
    environ = os.environ | env
    done = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        env=environ,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-3000:]


ACTIONS = {
    # the first registry use loads every entry point, nevergrad's wrapper among them
    "available": "import optimizers\noptimizers.available()",
    "get-ngopt": "import optimizers\noptimizers.get('ngopt')",
    "import-ngopt-module": "import optimizers.external.nevergrad_ngopt",
    "import-sb3-adapter": "import mount_env.sb3",
}


@pytest.mark.parametrize("action", sorted(ACTIONS))
def test_first_import_leaves_global_random_state(action: str) -> None:
    if "ngopt" in action or action == "available":
        pytest.importorskip("nevergrad")
    run_fresh(SEEDED + ACTIONS[action] + f"\ncheck({action!r})\n")


def test_first_rl_run_leaves_global_random_state() -> None:
    # the run imports SB3 (and torch) itself, lazily
    code = SEEDED + textwrap.dedent(
        """
        import numpy as np
        import optimizers

        optimizers.minimize(
            "ppo", lambda X: np.sum(X**2, axis=1), dim=2, budget=5, seed=0,
            n_steps=2, batch_size=2, n_epochs=1,
        )
        check("a first ppo run")
        """
    )
    run_fresh(code)


THREADS = """
if {torch_first}:  # imported first, as a user's script would: it loads its OpenMP runtime
    import torch

    torch.set_num_threads(1)
    assert torch.get_num_threads() == 1  # torch's thread pool is now set up
import numpy as np
import gymnasium as gym
import numba

import mount_env

env = gym.make("mount_env/EngineMount-v0")
env.reset(seed=0)
env.step(env.action_space.sample())  # one design: the serial kernel
rng = np.random.default_rng(0)
env.unwrapped.reward_batch(rng.uniform(-1.0, 1.0, (200, env.action_space.shape[0])))
import torch

assert torch.get_num_threads() == 1, torch.get_num_threads()
# numba keeps its own threads for its kernels
assert numba.get_num_threads() == 2, numba.get_num_threads()


@numba.njit(parallel=True)
def thread_ids(n):
    out = np.zeros(n, np.int64)
    for i in numba.prange(n):
        out[i] = numba.get_thread_id()
    return out


assert len(np.unique(thread_ids(10_000))) == 2
"""


@pytest.mark.skipif(find_spec("torch") is None, reason="needs torch")
@pytest.mark.parametrize("torch_first", [True, False], ids=["torch-set-to-1", "OMP_NUM_THREADS=1"])
def test_first_threaded_evaluation_leaves_thread_counts(torch_first: bool) -> None:
    # NUMBA_NUM_THREADS=2 takes the threaded kernel whatever the machine's core count
    env = {"NUMBA_NUM_THREADS": "2"}
    if not torch_first:
        env["OMP_NUM_THREADS"] = "1"  # the user's setting, read by torch when it is imported
    run_fresh(THREADS.format(torch_first=torch_first), **env)

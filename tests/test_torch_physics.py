"""The torch Function through a problem's penalised value: gradcheck, Adam, the module example."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from mount_env import problems  # noqa: E402
from mount_env.torch_physics import PenalizedValue, penalized_value  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _away_from_kinks(problem: problems.Problem, seed: int) -> np.ndarray:
    """A random normalised design whose penalised value is smooth around it: the active piece
    leads the next by 1 %, and no worst g_j is within 1e-3 of 0 or of another scenario's g_j
    (gradcheck steps 1e-6). Scenarios that differ only in speed have the very same modes: equal
    g_j are one function, no kink."""
    rng = np.random.default_rng(seed)
    for _ in range(200):
        a = rng.uniform(-0.9, 0.9, problem.dim)
        out = problem.value_and_gradient(a[None, :])
        top = np.sort(out.pieces[0])[::-1]
        smooth = len(top) == 1 or top[0] - top[1] > 1e-2 * top[0]
        s = len(problem.scenarios)
        g = out.constraint_pieces[0].reshape(s, -1)
        gs = np.sort(g, axis=0)[::-1]
        smooth &= bool(np.all(np.abs(gs[0]) > 1e-3))
        smooth &= s == 1 or bool(np.all((gs[0] - gs[1] > 1e-3) | (gs[0] == gs[1])))
        _, grad = problem.penalized_and_gradient(a[None, :])
        if smooth and np.all(np.isfinite(grad)):
            return a
    raise AssertionError("no smooth design found")


@pytest.mark.parametrize("name", ["paper", "paper-admissible", "i3-car"])
def test_gradcheck_away_from_kinks(name: str) -> None:
    problem = problems.get(name)
    a = _away_from_kinks(problem, seed=4)
    x = torch.tensor(a[None, :], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(
        lambda t: PenalizedValue.apply(t, problem), (x,), eps=1e-6, atol=1e-5, rtol=1e-4
    )


def test_forward_is_the_problems_penalised_value_bit_for_bit() -> None:
    problem = problems.get("paper-admissible")
    a = np.random.default_rng(1).uniform(-1, 1, (3, problem.dim))
    expected = problem.evaluate(problem.space.to_physical(a)).penalized
    x = torch.tensor(a, requires_grad=True)
    np.testing.assert_array_equal(penalized_value(problem, x).detach().numpy(), expected)
    np.testing.assert_array_equal(penalized_value(problem, x.detach()).numpy(), expected)
    one = penalized_value(problem, torch.tensor(a[0]))
    assert one.shape == () and one.item() == expected[0]


def test_a_few_adam_steps_reduce_the_value() -> None:
    problem = problems.get("paper")
    start = np.random.default_rng(7).uniform(-0.5, 0.5, (4, problem.dim))
    x = torch.tensor(start, requires_grad=True)
    optimiser = torch.optim.Adam([x], lr=0.02)
    first = penalized_value(problem, x).detach().clone()
    for _ in range(15):
        optimiser.zero_grad()
        penalized_value(problem, x).sum().backward()
        optimiser.step()
        with torch.no_grad():
            x.clamp_(-1.0, 1.0)
    last = penalized_value(problem, x).detach()
    assert torch.all(last < first), (first, last)


def test_bad_input_is_a_clear_error() -> None:
    problem = problems.get("paper")
    with pytest.raises(ValueError, match=r"shape \(B, 22\)"):
        penalized_value(problem, torch.zeros(2, 3, dtype=torch.float64))
    with pytest.raises(ValueError, match="floating-point"):
        penalized_value(problem, torch.zeros(22, dtype=torch.int64))
    with pytest.raises(ValueError, match=r"torch\.Tensor"):
        penalized_value(problem, np.zeros(22))


def test_the_module_example_runs() -> None:
    import mount_env.torch_physics as module

    example = re.search(r"trained through the model::\n\n(.*?)\n\n", module.__doc__, re.DOTALL)
    assert example is not None
    code = "\n".join(line[4:] for line in example.group(1).splitlines())
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr

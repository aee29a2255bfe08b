"""Backpropagate through a problem's physics: a ``torch.autograd.Function`` (issue 20, item 2).

:func:`penalized_value` maps a batch of NORMALISED designs (B, dim), in [-1, 1]^dim as the
optimisers see them, to the problem's penalised value (B,) in display units, ::

    penalized = value + penalty_weight · penalty_scale · Σ_j max(0, g_j)

(g_j the worst case over the scenarios), and its backward pass is the exact gradient of that
piecewise-smooth function: the active piece's (the largest mount peak of the worst scenario)
plus, for each violated g_j, its worst scenario's (see
:meth:`~mount_env.problems.Problem.penalized_and_gradient`). At a kink (a tie between pieces or
scenarios, a g_j exactly 0) it is one of the one-sided gradients; where the kernel leaves a
derivative undefined (a rigid-body mode, a repeated eigenvalue) and it is active, NaN.

So a network can be trained through the model::

    import torch
    from mount_env import problems
    from mount_env.torch_physics import penalized_value

    problem = problems.get("paper")
    net = torch.nn.Sequential(torch.nn.Linear(3, problem.dim), torch.nn.Tanh()).double()
    optimiser = torch.optim.Adam(net.parameters(), lr=1e-2)
    z = torch.randn(8, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    for _ in range(3):
        optimiser.zero_grad()
        loss = penalized_value(problem, net(z)).mean()
        loss.backward()
        optimiser.step()

The designs leave the graph as float64 NumPy arrays (the model runs in NumPy/numba, on the CPU);
the value and the gradient come back in the input's dtype and device. End a network in ``tanh``
to stay in the box: outside it the design space extrapolates linearly. torch is imported only
when the function is first used.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

__all__ = ["penalized_value"]  # and PenalizedValue, the Function, built on first use


@functools.cache
def _function_class() -> Any:
    import torch

    class PenalizedValue(torch.autograd.Function):
        """forward(designs (B, dim), problem) → penalised values (B,); backward: the exact
        gradient (computed in the forward pass, only when ``designs`` requires a gradient)."""

        @staticmethod
        def forward(ctx: Any, designs: Any, problem: Any) -> Any:
            X = designs.detach().to("cpu", torch.float64).numpy()
            if ctx.needs_input_grad[0]:
                value, grad = problem.penalized_and_gradient(X)
                ctx.save_for_backward(torch.as_tensor(grad).to(designs.device, designs.dtype))
            else:
                value = problem.evaluate(problem.space.to_physical(X)).penalized
            return torch.as_tensor(np.asarray(value)).to(designs.device, designs.dtype)

        @staticmethod
        def backward(ctx: Any, grad_output: Any) -> Any:
            (grad,) = ctx.saved_tensors
            return grad_output[:, None] * grad, None

    return PenalizedValue


def penalized_value(problem: Any, designs: Any) -> Any:
    """The penalised value of normalised designs, (B, dim) → (B,) or (dim,) → a scalar, as a
    differentiable torch tensor (see the module docstring)."""
    import torch

    from .problems import Problem

    if not isinstance(problem, Problem):
        raise ValueError(f"problem must be a mount_env Problem, got {type(problem).__name__}")
    if not isinstance(designs, torch.Tensor):
        raise ValueError(f"designs must be a torch.Tensor, got {type(designs).__name__}")
    if designs.ndim not in (1, 2) or designs.shape[-1] != problem.dim:
        raise ValueError(
            f"designs must have shape (B, {problem.dim}) or ({problem.dim},), "
            f"got {tuple(designs.shape)}"
        )
    if not designs.is_floating_point():
        raise ValueError(f"designs must be a floating-point tensor, got dtype {designs.dtype}")
    batch = designs if designs.ndim == 2 else designs[None, :]
    out = _function_class().apply(batch, problem)
    return out if designs.ndim == 2 else out[0]


def __getattr__(name: str) -> Any:
    if name == "PenalizedValue":  # the Function itself, built (and torch imported) on demand
        return _function_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

"""The network trained through the physics gradient (benchmark.physics_policy): its gradient, that
training lowers the loss, determinism, the evaluation count, bad arguments and save/load."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

torch = pytest.importorskip("torch")

from mount_env.benchmark import physics_policy as pp  # noqa: E402
from mount_env.benchmark.amortized import FAMILY_RANGES, TEST_SEED_BASE, make_env  # noqa: E402
from mount_env.problems import Problem  # noqa: E402

PAPER = {"problem": "paper"}
TEST_SEEDS = tuple(TEST_SEED_BASE + i for i in range(6))


@pytest.fixture(scope="module")
def family():
    settings = pp.family_settings(PAPER)
    env = make_env("mount_env/EngineMountRandomized-v0", settings.env_kwargs)
    yield settings, env
    env.close()


def _engines(family, seeds):
    settings, env = family
    return pp.draw_engines(settings, seeds, env)


def _net(obs_dim: int, act_dim: int, hidden: tuple[int, ...], seed: int):
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return pp.build_network(obs_dim, act_dim, hidden, "float64")


def _loss(net, engines) -> float:
    """Mean log penalised value of the net's designs, from the problems' own evaluate."""
    with torch.no_grad():
        actions = net(
            torch.as_tensor(np.stack([e.observation for e in engines]), dtype=torch.float64)
        )
    values = [
        e.problem.evaluate(e.design_of(a.numpy())[None, :]).penalized[0]
        for e, a in zip(engines, actions, strict=True)
    ]
    return float(np.mean(np.log(values)))


def _weights(net) -> np.ndarray:
    return torch.nn.utils.parameters_to_vector(net.parameters()).detach().numpy().copy()


def test_gradient_is_a_central_difference_of_the_loss(family) -> None:
    engines = _engines(family, (3, 4, 5))
    problem = engines[0].problem
    net = _net(engines[0].observation.size, problem.dim, (2,), seed=1)
    batch = pp.backward_loss(net, engines)
    assert (batch.kept, batch.skipped) == (3, 0)
    assert batch.mean_loss == pytest.approx(_loss(net, engines), rel=1e-12)
    grad = torch.cat([p.grad.reshape(-1) for p in net.parameters()]).numpy()
    w = _weights(net)
    fd = np.empty_like(w)
    h = 1e-6  # float64 values of ~1e2 µm: a rounding error ~1e-14 relative, far below h²·curvature
    for j in range(w.size):
        side = []
        for sign in (1, -1):
            shifted = w.copy()
            shifted[j] += sign * h
            torch.nn.utils.vector_to_parameters(torch.as_tensor(shifted), net.parameters())
            side.append(_loss(net, engines))
        fd[j] = (side[0] - side[1]) / (2 * h)
    np.testing.assert_allclose(grad, fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())
    assert np.abs(grad).max() > 0


def test_non_finite_samples_are_skipped_and_counted(family, monkeypatch) -> None:
    """One engine whose gradient is NaN: left out of the mean, the others' gradient unchanged."""
    engines = _engines(family, (7, 8, 9))
    bad = engines[1].problem
    original = Problem.penalized_and_gradient

    def poisoned(self, X):
        value, grad = original(self, X)
        return value, np.full_like(grad, np.nan) if self is bad else grad

    monkeypatch.setattr(Problem, "penalized_and_gradient", poisoned)
    net = _net(engines[0].observation.size, bad.dim, (4,), seed=2)
    batch = pp.backward_loss(net, engines)
    grad_all = torch.cat([p.grad.reshape(-1) for p in net.parameters()]).numpy().copy()
    net.zero_grad()
    good = pp.backward_loss(net, [engines[0], engines[2]])
    grad_good = torch.cat([p.grad.reshape(-1) for p in net.parameters()]).numpy()
    assert (batch.kept, batch.skipped) == (2, 1)
    assert np.all(np.isfinite(grad_all))
    np.testing.assert_allclose(grad_all, grad_good, rtol=1e-12, atol=0)
    assert batch.mean_loss == pytest.approx(good.mean_loss, rel=1e-12)


def test_a_family_member_reads_its_entries_of_the_action() -> None:
    """In a family of layouts (the inline three ignores the four's fourth lead angle), the loss is
    the member's value of ``design_of(action)`` and no gradient reaches the entries it ignores."""
    settings = pp.family_settings({"problems": ["i4-car", "i3-car"], "ranges": FAMILY_RANGES})
    env = make_env("mount_env/EngineMountRandomized-v0", settings.env_kwargs)
    try:
        engines = pp.draw_engines(settings, range(8), env)
    finally:
        env.close()
    three = [e for e in engines if e.problem.dim < e.layout.dim]
    assert three, "no inline three drawn"
    engine = three[0]
    net = _net(engine.observation.size, engine.layout.dim, (2,), seed=0)
    batch = pp.backward_loss(net, [engine])
    assert batch.mean_loss == pytest.approx(_loss(net, [engine]), rel=1e-12)
    ignored = np.setdiff1d(np.arange(engine.layout.dim), engine.layout.takes[engine.member_index])
    assert ignored.size > 0
    last = list(net.parameters())
    np.testing.assert_array_equal(last[-2].grad.numpy()[ignored], 0.0)  # output weights' rows
    np.testing.assert_array_equal(last[-1].grad.numpy()[ignored], 0.0)  # and biases
    assert np.abs(last[-1].grad.numpy()).max() > 0


def test_a_short_run_lowers_the_loss_on_held_out_engines(family) -> None:
    engines = _engines(family, TEST_SEEDS)
    result = pp.train_physics_policy(PAPER, evaluations=320, seed=0, lr=1e-2)
    obs_dim, act_dim = result.settings["obs_dim"], result.settings["act_dim"]
    untrained = _net(obs_dim, act_dim, pp.DEFAULT_HIDDEN, seed=0)
    before, after = _loss(untrained, engines), _loss(result.net, engines)
    # The trainer's first batch is the untrained net's: the same weights the test built.
    first = pp.backward_loss(untrained, pp.draw_engines(family[0], _train_seeds(0, 16), family[1]))
    assert first.mean_loss == pytest.approx(result.loss_curve[0][1], rel=1e-12)
    assert after < before - 0.1, (before, after)  # e^-0.1: 10 % lower penalised values


def _train_seeds(seed: int, n: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, TEST_SEED_BASE, size=n)


def test_same_seed_same_weights_and_no_global_state_changed() -> None:
    np_state = np.random.get_state()[1].copy()  # noqa: NPY002  (that it is left alone is the point)
    torch_state = torch.get_rng_state()
    threads = torch.get_num_threads()
    a = pp.train_physics_policy(PAPER, evaluations=24, seed=5, batch_engines=8, hidden=(8,))
    b = pp.train_physics_policy(PAPER, evaluations=24, seed=5, batch_engines=8, hidden=(8,))
    c = pp.train_physics_policy(PAPER, evaluations=24, seed=6, batch_engines=8, hidden=(8,))
    np.testing.assert_array_equal(_weights(a.net), _weights(b.net))
    assert a.loss_curve == b.loss_curve
    assert not np.array_equal(_weights(a.net), _weights(c.net))
    assert torch.equal(torch.get_rng_state(), torch_state)
    np.testing.assert_array_equal(np.random.get_state()[1], np_state)  # noqa: NPY002
    assert torch.get_num_threads() == threads


def test_evaluations_are_counted_exactly(monkeypatch) -> None:
    rows: list[int] = []
    original = Problem.penalized_and_gradient

    def counted(self, X):
        rows.append(len(X))
        return original(self, X)

    monkeypatch.setattr(Problem, "penalized_and_gradient", counted)
    result = pp.train_physics_policy(PAPER, evaluations=37, seed=0, batch_engines=16, hidden=(4,))
    assert sum(rows) == result.evaluations == 37
    assert [e for e, _ in result.loss_curve] == [16, 32, 37]
    assert result.skipped == 0
    assert result.wall_time_s > 0 and result.cpu_time_s > 0


@given(
    st.integers(2, 10_000),
    st.floats(1e-6, 1.0),
    st.floats(0.0, 1.0),
)
def test_cosine_lr_falls_from_lr_to_lr_final(steps: int, lr: float, fraction: float) -> None:
    final = lr * fraction
    rates = [pp.cosine_lr(k, steps, lr, final) for k in range(steps)]
    assert rates[0] == pytest.approx(lr, rel=1e-12)
    assert rates[-1] == pytest.approx(final, rel=1e-9, abs=1e-15)
    assert all(a >= b - 1e-15 for a, b in itertools.pairwise(rates))
    assert all(pp.cosine_lr(k, steps, lr, None) == lr for k in (0, steps - 1))


def test_lr_final_decays_the_steps_lr_final_equal_to_lr_does_not() -> None:
    """lr_final = lr is the constant rate, bit for bit; a lower lr_final changes the weights."""
    common = {"evaluations": 32, "seed": 2, "batch_engines": 8, "hidden": (8,), "lr": 1e-2}
    constant = pp.train_physics_policy(PAPER, **common)
    same = pp.train_physics_policy(PAPER, lr_final=1e-2, **common)
    decayed = pp.train_physics_policy(PAPER, lr_final=0.0, **common)
    np.testing.assert_array_equal(_weights(constant.net), _weights(same.net))
    assert not np.array_equal(_weights(constant.net), _weights(decayed.net))
    assert decayed.settings["lr_final"] == 0.0 and constant.settings["lr_final"] is None


@given(st.integers(max_value=0))
def test_bad_evaluations(value: int) -> None:
    with pytest.raises(ValueError, match=rf"evaluations must be an integer >= 1, got {value}"):
        pp.train_physics_policy(PAPER, evaluations=value, seed=0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"batch_engines": 0}, r"batch_engines must be an integer >= 1, got 0"),
        ({"batch_engines": 2.0}, r"batch_engines must be an integer >= 1, got 2\.0"),
        ({"evaluations": True}, r"evaluations must be an integer >= 1, got True"),
        ({"lr": 0.0}, r"lr must be a finite number > 0, got 0\.0"),
        ({"lr": -1e-3}, r"lr must be a finite number > 0, got -0\.001"),
        ({"lr": float("nan")}, r"lr must be a finite number > 0, got nan"),
        (
            {"lr": 3e-3, "lr_final": 0.1},
            r"lr_final must be None or a finite number in \[0, lr\] = \[0, 0\.003\], got 0\.1",
        ),
        ({"lr_final": -1e-4}, r"lr_final must be None or a finite number in \[0, lr\]"),
        ({"seed": -1}, r"seed must be an integer >= 0, got -1"),
        ({"hidden": (8, 0)}, r"hidden widths must be an integer >= 1, got 0"),
        ({"dtype": "float16"}, r"dtype must be one of float64, float32, got 'float16'"),
    ],
)
def test_bad_arguments_name_parameter_value_and_range(kwargs, message) -> None:
    args = {"evaluations": 10, "seed": 0, **kwargs}
    with pytest.raises(ValueError, match=message):
        pp.train_physics_policy(PAPER, **args)


def test_bad_env_kwargs() -> None:
    with pytest.raises(ValueError, match=r"unknown key\(s\) 'reward'; allowed: problem"):
        pp.train_physics_policy({"problem": "paper", "reward": "log"}, evaluations=1, seed=0)


def test_save_load_round_trips_predictions(tmp_path, family) -> None:
    result = pp.train_physics_policy(PAPER, evaluations=16, seed=3, batch_engines=8, hidden=(8,))
    pp.save(result, tmp_path / "policies" / "physics")
    torch_state = torch.get_rng_state()
    loaded = pp.load(tmp_path / "policies" / "physics")
    assert torch.equal(torch.get_rng_state(), torch_state)
    obs = np.stack([e.observation for e in _engines(family, TEST_SEEDS)])
    np.testing.assert_array_equal(loaded.predict(obs), result.predict(obs))
    np.testing.assert_array_equal(loaded.predict(obs[0]), result.predict(obs[0]))
    # One row and a batch take different BLAS kernels: equal to rounding, not to the bit.
    np.testing.assert_allclose(result.predict(obs[0]), result.predict(obs)[0], rtol=1e-12)
    assert loaded.loaded and not result.loaded
    assert loaded.settings == result.settings
    assert (loaded.evaluations, loaded.loss_curve) == (result.evaluations, result.loss_curve)
    assert np.all(np.abs(result.predict(obs)) <= 1.0)
    with pytest.raises(ValueError, match=r"observation must have shape \(8,\) or \(n, 8\)"):
        result.predict(obs[:, :3])

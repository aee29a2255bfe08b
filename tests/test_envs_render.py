"""Rendering: rgb_array pictures of the block, mounts and orbits; headless human mode."""

from __future__ import annotations

import pickle
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from matplotlib.image import imsave

import mount_env  # noqa: F401 - registers the environments
from mount_env import PAPER_DESIGNS, PAPER_SPACE
from mount_env.envs import ENV_IDS
from mount_env.render import HumanViewer, orbit_magnification, render_design

PICTURES = Path("/tmp")


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_rgb_array_render_is_a_uint8_picture(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    before = env.render()
    env.step(PAPER_SPACE.to_normalized(PAPER_DESIGNS["paper-run-1"]))
    frame = env.render()
    for picture in (before, frame):
        assert isinstance(picture, np.ndarray) and picture.dtype == np.uint8
        assert picture.ndim == 3 and picture.shape[2] == 3
    assert frame.shape == (420, 800, 3)
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 20  # drawn, not blank
    # The mounts' colours appear only once a design has been chosen.
    assert not np.array_equal(before, frame)
    imsave(PICTURES / f"mount_env_{env_id.split('/')[1]}.png", frame)


def test_render_without_a_mode_warns_and_returns_none():
    env = gym.make("mount_env/EngineMount-v0").unwrapped
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_human_mode_is_silent_without_a_display(env_id, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", ".*is out of date", DeprecationWarning)  # v0: v1 exists
        env = gym.make(env_id, render_mode="human")
        env.reset(seed=0)
        env.step(env.action_space.sample())
        assert env.render() is None
        clone = pickle.loads(pickle.dumps(env))
        assert clone.render() is None
        env.close()
        env.close()  # closing twice is allowed


def test_human_viewer_does_nothing_headless(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    viewer = HumanViewer(fps=4)
    viewer.show(np.zeros((4, 4, 3), dtype=np.uint8))
    viewer.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_vector_render_returns_one_picture_per_sub_environment(env_id):
    envs = gym.make_vec(env_id, num_envs=2, render_mode="rgb_array")
    envs.reset(seed=0)
    envs.step(np.zeros((2, 22)))
    frames = envs.render()
    assert isinstance(frames, tuple) and len(frames) == 2
    assert all(f.shape == (420, 800, 3) and f.dtype == np.uint8 for f in frames)


def test_render_design_draws_block_mounts_and_orbits():
    design = PAPER_DESIGNS["paper-run-1"]
    frame = render_design(design, title="paper-run-1", width=640, height=360)
    assert frame.shape == (360, 640, 3)
    block_only = render_design(None, width=640, height=360)
    changed = np.any(frame != block_only, axis=-1)
    assert changed.mean() > 0.005  # mounts, orbits and text on top of the same block
    imsave(PICTURES / "mount_env_render.png", render_design(design, title="paper-run-1"))


@pytest.mark.parametrize(
    ("peak_m", "expected"), [(93.7e-6, 500.0), (364e-6, 100.0), (1e-3, 50.0), (0.0, 1.0)]
)
def test_orbit_magnification_is_a_round_number(peak_m, expected):
    assert orbit_magnification(peak_m) == expected

"""Offscreen rendering of Arm4DOF-v0: backend choice, non-blank frames, poses, depth, clean close."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.passive_env_checker import env_render_passive_checker

import arm4dof  # noqa: F401 - registers Arm4DOF-v0
from arm4dof.envs.render.gl_backend import select_backend
from arm4dof.errors import GLBackendError

ROOT = Path(__file__).resolve().parents[1]

try:
    BACKEND = select_backend()[0]
except GLBackendError as _exc:  # pragma: no cover - depends on the machine
    pytest.skip(f"neither egl nor osmesa works here: {_exc}", allow_module_level=True)


def _frame(env: gym.Env, q: list[float] | None = None) -> np.ndarray:
    env.reset(seed=0, options=None if q is None else {"q0_rad": q})
    return env.render()


@pytest.fixture
def rgb_env():
    env = gym.make("Arm4DOF-v0", render_mode="rgb_array", width=160, height=120)
    yield env
    env.close()


def test_rgb_frame_shows_the_arm(rgb_env) -> None:
    frame = _frame(rgb_env)
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 10  # not blank
    model = rgb_env.unwrapped.model
    rgba = model.geom_rgba.copy()
    model.geom_rgba[2:, 3] = 0.0  # hide the arm's geoms (0, 1 are the floor and the shoulder mount)
    try:
        hidden = rgb_env.render()
    finally:
        model.geom_rgba[:] = rgba
    changed = np.any(frame != hidden, axis=-1).mean()
    assert changed > 0.01  # the arm covers a visible part of the image


def test_two_poses_give_different_pixels(rgb_env) -> None:
    a, b = _frame(rgb_env), _frame(rgb_env, [1.0, -0.5, 0.8, 0.3])
    assert np.any(a != b, axis=-1).mean() > 0.01
    assert np.array_equal(_frame(rgb_env), a)  # deterministic, and no black frame after reset


def test_frames_after_reset_and_close_are_not_black(rgb_env) -> None:
    first = _frame(rgb_env)
    for _ in range(3):
        rgb_env.step(np.full(4, 20.0))
    rgb_env.reset(seed=0)
    assert np.array_equal(rgb_env.render(), first)
    rgb_env.close()
    rgb_env.close()  # idempotent
    assert np.array_equal(rgb_env.render(), first)  # a new renderer after close


def test_depth_frame_in_metres() -> None:
    env = gym.make("Arm4DOF-v0", render_mode="depth_array", width=160, height=120, camera="reach")
    env.reset(seed=0)
    depth = env.render()
    env_render_passive_checker(env)
    env.close()
    assert depth.shape == (120, 160) and depth.dtype == np.float32
    # The camera is 4.1 m from the tip (1, 1, 1) m and 3.2 m from the joint-1 axis.
    assert 2.0 < depth.min() < 4.5 and np.all(np.isfinite(depth))


def test_cameras_differ() -> None:
    frames = []
    for cam in ("reach", "top"):
        env = gym.make("Arm4DOF-v0", render_mode="rgb_array", width=64, height=48, camera=cam)
        frames.append(_frame(env))
        env.close()
    assert not np.array_equal(*frames)


def _run(code: str, **env_vars: str) -> subprocess.CompletedProcess:
    env = {**os.environ, **env_vars}
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=60)


def test_no_noise_at_exit_without_close() -> None:
    # v1, the current version: making v0 prints Gymnasium's "out of date" DeprecationWarning since v1 exists
    code = ("import gymnasium, arm4dof; e = gymnasium.make('arm4dof:Arm4DOF-v1', render_mode='rgb_array', width=32, "
            "height=32); e.reset(seed=0); print(e.render().shape)")
    out = _run(code)
    assert out.returncode == 0 and out.stdout.strip() == "(32, 32, 3)" and out.stderr == ""


def test_mujoco_gl_is_honoured() -> None:
    # MUJOCO_GL=osmesa: either osmesa is installed and used, or a clear error names libosmesa6.
    code = ("try:\n    import arm4dof\n    from arm4dof.envs.render.gl_backend import select_backend\n"
            "    print(select_backend()[0])\n"
            "except Exception as e:\n    print('ERR', type(e).__name__, e)")
    out = _run(code, MUJOCO_GL="osmesa")
    assert out.stdout.startswith("osmesa") or (
        out.stdout.startswith("ERR GLBackendError") and "libosmesa6" in out.stdout), out

"""``Arm4DOF-v1``: the arm as a learner meets it (Gymnasium v5 conventions), with a residual mode."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle
from numpy.typing import NDArray

from arm4dof import controllers
from arm4dof.envs.core import ActionPolicy, Rollout
from arm4dof.envs.core.residual import ResidualPolicy
from arm4dof.envs.gym.arm_env import Arm4DOFEnv, check_action
from arm4dof.envs.gym.reaches import GOAL_FEATURES, RandomReaches, goal_features, task_bump_m
from arm4dof.envs.gym.task import reset_options
from arm4dof.envs.render.human import HumanViewer, NoDisplayError, has_display, require_display
from arm4dof.errors import UsageError

__all__ = ["Arm4DOFEnvV1", "DIRECT_WEIGHTS", "RESIDUAL_WEIGHTS", "RESIDUAL_SCALE_NM", "NoDisplayError"]

#: Default ``residual_scale_nm`` of the residual mode [N m].
RESIDUAL_SCALE_NM = 10.0
#: Default reward weights (tracking [1/m], energy [1/J], effort [-]) of the direct mode: 0.2 m of tip
#: error costs 1 per step, a full voltage on every motor 0.04.
DIRECT_WEIGHTS = (5.0, 0.0, 0.01)
#: Of the residual mode: 1 mm of tip error costs 1 per step, 20 mJ drawn in a step 1.
RESIDUAL_WEIGHTS = (1000.0, 50.0, 0.0)


class Arm4DOFEnvV1(Arm4DOFEnv):
    r"""Reach with the 4-DOF arm of Lazarević (2005), at a learner's control rate, one policy for many reaches.

    The same arm, motors, core rollout and reward terms as ``Arm4DOF-v0``
    (:class:`~arm4dof.envs.gym.arm_env.Arm4DOFEnv`, whose docstring has the physics); v1 changes
    the defaults and the conventions, and adds tasks and a residual mode.

    ## Action Space
    ``Box(-1, 1, (4,), float32)``; out-of-range actions are clipped, NaN, inf, a wrong shape or a
    bool, complex or text dtype raise ``ActionError``. Held for ``frame_skip`` physics steps (1 ms each).

    * **direct** (``base_controller=None``): the motor voltages u = 48 V * a (``action="voltage"``)
      or the joint torques tau = 47.07 N m * a (``action="torque"``).
    * **residual** (``base_controller="velocity"`` or any criterion): the criterion runs every
      physics step exactly as in ``arm4dof run`` (built by ``controllers.controller_options``:
      ``weights="model"`` for the synergy criteria) and the action adds the bounded joint-torque
      correction ``residual_scale_nm * a`` to its command (:mod:`arm4dof.envs.core.residual`).
      With a = 0 and ``task="paper"`` the episode is ``arm4dof run --controller NAME``: after
      round(T / dt) steps q is its q(T), bit for bit.

    ## Observation Space
    ``Box(-inf, inf, (31,), float64)``: v0's 24 entries (q, qd, currents, tip, x_ref, xd_ref,
    xdd_ref), then the goal features (:mod:`arm4dof.envs.gym.reaches`):

    | Index | Observation              | Unit |
    |-------|--------------------------|------|
    | 24-26 | x_ref(t) - x             | m    |
    | 27-29 | xk - x (the goal)        | m    |
    | 30    | phase min(t / T, 1)      | -    |

    ## Tasks
    ``task="paper"``: eqs 90-91 as printed (T = 1 s). ``task="random"``: a reachable reach drawn
    from the episode's generator (``reset(seed=...)``) from the ranges of
    :class:`~arm4dof.envs.gym.reaches.RandomReaches`: q0 ~ U[-1, 1] rad (inside the joint ranges), xk the tip at
    q0 + U[-0.5, 0.5] rad with |xk - x0| in [0.1, 0.5] m, T ~ U[0.5, 1.5] s, the path 0.7-2.1 m from
    the shoulder, b = 0 in eq 90. ``reset`` options
    (v0's keys) override the drawn values; a given ``start_m`` without ``q0_rad`` is solved by inverse
    kinematics, as in v0, so the arm starts there.

    ## Rewards
    Dense, O(1) per step: ``reward = reward_tracking + reward_energy + reward_effort`` (v0's terms,
    each in ``info``) with mode-dependent default weights: direct ``tracking_weight=5`` /m,
    ``effort_weight=0.01``; residual ``tracking_weight=1000`` /m, ``energy_weight=50`` /J. ``info``
    also holds ``goal_error_m`` = |xk - x| [m]. Baselines (direct, ``task="random"``, 200 steps):
    see ``docs/rl.md``.

    ## Episode End
    Never terminated. The env does not truncate itself: the registered ``max_episode_steps=200``
    (2 s at 100 Hz; ``TimeLimit``, and the batched env) does; after T the reference holds xk.
    A diverged simulation truncates at once, as in v0.
    A copied or unpickled env starts un-reset, as in v0 (rebuilt from its arguments): call ``reset()``
    before stepping it.

    ## Arguments
    | Parameter | Default | Description |
    |---|---|---|
    | ``xml_file`` | ``None`` | MJCF file; ``None`` is the shipped arm |
    | ``site``, ``joint_limits`` | ``None``, ``"model"`` | as v0: the task site; ``"human"`` ranges for the paper's arm |
    | ``attach_motors`` | ``None`` | as v0: a datasheet TOML whose dcmotors replace the model's actuators |
    | ``frame_skip`` | 10 | physics steps per action: 100 Hz control, 1 kHz physics |
    | ``task`` | ``"paper"`` | ``"paper"`` or ``"random"`` |
    | ``base_controller`` | ``None`` | criterion of the residual mode (``controllers.CONTROLLERS``) |
    | ``residual_scale_nm`` | 10.0 | residual mode only: torque of a full action per joint, in (0, 47.07] [N m] |
    | ``action`` | ``"voltage"`` | direct mode: ``"voltage"`` or ``"torque"`` |
    | ``settle_s`` | 1.0 | time after T in ``info["n_steps"]`` and the reference table [s] |
    | ``reset_noise_scale`` | 0.0 | standard deviation of the noise on q0, qd0 |
    | ``tracking_weight``, ``energy_weight``, ``effort_weight`` | by mode | reward weights |
    | ``render_mode`` | ``None`` | ``"human"`` (MuJoCo's viewer), ``"rgb_array"``, ``"depth_array"`` |
    | ``width``, ``height`` | 480, 480 | image size [px] |
    | ``camera_name``, ``camera_id`` | ``None`` | camera (at most one; default the ``"reach"`` camera) |

    ``metadata["render_fps"]`` is the control rate, round(1 / (1 ms * frame_skip)). An env's
    ``metadata["render_modes"]`` lists ``"human"`` only where a window can open
    (:func:`~arm4dof.envs.render.human.has_display`: GLFW initialises on the display), so Gymnasium's
    ``check_env``, which renders every listed mode, passes headless; the class's lists it for ``gym.make``.

    ## Version History
    * v1: 100 Hz control (``frame_skip=10``), [-1, 1] actions, registered ``max_episode_steps``,
      +-inf observation bounds with goal features, v5 kwargs (``xml_file``, ``camera_name``,
      ``camera_id``), ``render_mode="human"``, random reaches, the residual mode, dense O(1) reward.
    * v0: kept as it was (1 kHz, volts, 24 observations, self-truncating); see ``Arm4DOFEnv``.
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 100}
    truncates_itself = False

    def __init__(self, *, xml_file: str | None = None, site: str | None = None, joint_limits: str = "model",
                 attach_motors: str | None = None,
                 frame_skip: int = 10, task: str = "paper",
                 base_controller: str | None = None, residual_scale_nm: float | None = None, action: str = "voltage",
                 settle_s: float = 1.0, reset_noise_scale: float = 0.0, tracking_weight: float | None = None,
                 energy_weight: float | None = None, effort_weight: float | None = None,
                 render_mode: str | None = None, width: int = 480, height: int = 480,
                 camera_name: str | None = None, camera_id: int | None = None) -> None:
        task_bump_m(task)  # an unknown task raises here
        self.task_name, self.reaches = task, RandomReaches()
        if base_controller is not None:
            controllers.controller_class(base_controller)  # an unknown name raises here
            if action != "voltage":
                raise UsageError("the residual mode's action is a torque correction: drop action=")
            residual_scale_nm = RESIDUAL_SCALE_NM if residual_scale_nm is None else residual_scale_nm
        elif residual_scale_nm is not None:
            raise UsageError(f"residual_scale_nm is an option of the residual mode (give base_controller=...); "
                             f"the direct mode has none, got residual_scale_nm={residual_scale_nm!r}")
        self.base_controller, self.residual_scale_nm = base_controller, residual_scale_nm
        defaults = RESIDUAL_WEIGHTS if base_controller else DIRECT_WEIGHTS
        given = (tracking_weight, energy_weight, effort_weight)
        w = [d if g is None else g for g, d in zip(given, defaults)]
        if camera_name is not None and camera_id is not None:
            raise UsageError("give camera_name or camera_id, not both")
        camera = camera_name if camera_name is not None else (camera_id if camera_id is not None else "reach")
        if render_mode == "human":
            require_display()
        self._scratch, self._viewer = None, None
        super().__init__(model_path=xml_file, site=site, joint_limits=joint_limits, attach_motors=attach_motors,
                         frame_skip=frame_skip,
                         action=action, settle_s=settle_s,
                         reset_noise_scale=reset_noise_scale, normalize_action=True, tracking_weight=w[0],
                         energy_weight=w[1], effort_weight=w[2], render_mode=render_mode, width=width,
                         height=height, camera=camera)
        if not has_display():  # after require_display, so render_mode="human" keeps it
            modes = [m for m in self.metadata["render_modes"] if m != "human"]
            self.metadata = {**self.metadata, "render_modes": modes}
        EzPickle.__init__(self, xml_file=xml_file, site=site, joint_limits=joint_limits, attach_motors=attach_motors,
                          frame_skip=frame_skip,
                          task=task, base_controller=base_controller,
                          residual_scale_nm=residual_scale_nm, action=action, settle_s=settle_s,
                          reset_noise_scale=reset_noise_scale, tracking_weight=tracking_weight,
                          energy_weight=energy_weight, effort_weight=effort_weight, render_mode=render_mode,
                          width=width, height=height, camera_name=camera_name, camera_id=camera_id)

    def default_bump_m(self, model_bump_m: tuple[float, float, float]) -> tuple[float, float, float]:
        """``task="paper"``: the model's reach (eq 90 on the paper's arm); random reaches: b = 0."""
        return model_bump_m if self.task_name == "paper" else task_bump_m(self.task_name)

    def _setup_spaces(self) -> None:
        super()._setup_spaces()
        size = self.observation_space.shape[0] + sum(n for _, n in GOAL_FEATURES)
        self.observation_space = spaces.Box(-np.inf, np.inf, (size,), dtype=np.float64)
        self._goal_at = size - 4  # xk - x, then the phase

    def make_policy(self, batch_size: int) -> ActionPolicy | ResidualPolicy:
        """The agent's action (direct) or the criterion plus the held correction (residual)."""
        if self.base_controller is None:
            return super().make_policy(batch_size)
        options, _ = controllers.controller_options(self.base_controller)
        ctrl = controllers.make(self.base_controller, self.robot, **options)
        return ResidualPolicy(ctrl, batch_size, self.residual_scale_nm)

    def physical_action(self, action: Any, shape: tuple[int, ...]) -> NDArray:
        """Direct: volts or newton metres; residual: the normalised correction, clipped to [-1, 1]."""
        if self.base_controller is None:
            return super().physical_action(action, shape)
        return np.clip(check_action(action, shape), -1.0, 1.0)

    def episode_options(self, rng: np.random.Generator, options: Any) -> Any:
        """Random reaches: one drawn from ``rng``, the given options over it."""
        if self.task_name != "random":
            return options
        if self._scratch is None:
            self._scratch = mujoco.MjData(self.model)
        given = reset_options(options)  # a UsageError for anything but a mapping, before drawing
        drawn = self.reaches.draw(self.robot, self._scratch, rng)
        if "start_m" in given and "q0_rad" not in given:
            del drawn["q0_rad"]  # the drawn angles belong to the drawn start: a given start is solved by IK
        return {**drawn, **given}

    def score(self, rollout: Rollout, energy_j: NDArray, voltage_v: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """v0's observation with the goal features appended, its reward and info table."""
        state, ref = rollout.observe()
        obs, reward, table = self.scoring(state, ref, energy_j, voltage_v)
        reach = rollout.task.reach
        features = goal_features(state.tip_m, ref.x_m, reach.end_m, state.time_s, reach.duration_s)
        return np.concatenate([obs, features], axis=1), reward, table

    def extra_info(self, obs: NDArray) -> dict[str, NDArray]:
        """``goal_error_m``: |xk - x| [m], ``(B,)``."""
        return {"goal_error_m": np.linalg.norm(obs[:, self._goal_at:self._goal_at + 3], axis=1)}

    def step(self, action: Any) -> tuple[NDArray, float, bool, bool, dict[str, Any]]:
        out = super().step(action)
        if self.render_mode == "human":
            self.render()
        return out

    def render(self) -> NDArray | None:
        """``"human"``: refresh the viewer window; otherwise v0's offscreen frame."""
        if self.render_mode != "human":
            return super().render()
        if self._viewer is None:
            cam = self._render_args["camera"]
            cam_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, cam) if isinstance(cam, str) else cam
            self._viewer = HumanViewer(self.model, self.data, int(cam_id))
        self._viewer.sync()
        return None

    def close(self) -> None:
        """Close the viewer and free the renderer (idempotent)."""
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        super().close()

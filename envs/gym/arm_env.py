"""``Arm4DOF-v0``: the human-like reach of Lazarević (2005) as a Gymnasium environment.

The class docstring is the environment's documentation (spaces, rewards, arguments, versions). Its action
box is built by :func:`~arm4dof.envs.gym.action_check.action_box`, and each step's physics is one
:func:`~arm4dof.envs.gym.control_period.control_period`, shared with the batched environment.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.error import ClosedEnvironmentError, ResetNeeded
from gymnasium.utils import EzPickle
from numpy.typing import ArrayLike, NDArray

from arm4dof.assets.build import ModelSource
from arm4dof.controllers.errors import is_int
from arm4dof.controllers.robot import Robot
from arm4dof.envs.core import ActionPolicy, DataStepper, ReachTask, Rollout, StartNoise
from arm4dof.envs.core.actions import ACTION_MODES
from arm4dof.envs.core.model_reach import model_reach
from arm4dof.envs.core.trajectory import PAPER_BUMP_M
from arm4dof.envs.gym.action_check import ActionError, action_box, check_action
from arm4dof.envs.gym.control_period import control_period
from arm4dof.envs.gym.task import (INFO_KEYS, WARNING_NAMES, Episode, RewardWeights, Scoring, observation_slices,
                                   observation_space, plan_episode)
from arm4dof.envs.render.offscreen import OffscreenRenderer
from arm4dof.errors import UsageError

__all__ = ["Arm4DOFEnv", "ActionError", "check_action"]


class Arm4DOFEnv(gym.Env, EzPickle):
    r"""Track the human-like reach of eqs 90-91 with a 4-DOF arm driven by four DC motors.

    ## Description
    The arm of Lazarević (2005), section 4 (``assets/arm4dof.xml``): four hinges q1..q4, three
    1 m, 1 kg segments, tip site ``H``, one maxon RE 40 + GP 42 C motor per joint modelled by
    MuJoCo's ``<dcmotor>`` with winding inductance (eqs 9-11). The task is to make the tip follow
    x_ref(t) = x0 + alpha(t)(xk - x0) + beta(t)(0, 2, -1) (eq 90) from x0 to xk in T seconds.

    ## Action Space
    ``Box(low=ctrlrange[:, 0], high=ctrlrange[:, 1], shape=(4,), float32)``. Out-of-range actions
    are **clipped** to the box; NaN, inf, a wrong shape or a dtype that is not real numbers (bool,
    complex, text) raise ``ActionError`` (a ``ValueError``). The action is held for ``frame_skip``
    physics steps.

    | Num | Action (``action="voltage"``, default) | Min | Max | Unit |
    |-----|----------------------------------------|-----|-----|------|
    | 0-3 | terminal voltage u of motor m1..m4      | -48 | 48  | V    |

    With ``action="torque"`` the action is the joint torque tau of q1..q4 in
    ``[-h, h]``, h = N K i_max = 47.07 N m (eq 12), turned into voltages by
    ``arm4dof.controllers.motor.torque_to_voltage`` (the inverse of eqs 9-11) at the start of the period.
    With ``normalize_action=True`` the box is [-1, 1] and the action is scaled by the limit
    (48 V or h); Gymnasium's checker recommends such a box.

    ## Observation Space
    ``Box(24,)`` float64, in this order (finite sentinel bounds +-1e9, tip +-1e3 m):

    | Index | Observation                               | Unit   |
    |-------|-------------------------------------------|--------|
    | 0-3   | joint angles q1..q4                       | rad    |
    | 4-7   | joint velocities qd1..qd4                 | rad/s  |
    | 8-11  | winding currents i1..i4 (``data.act``)    | A      |
    | 12-14 | tip position x (site ``H``)               | m      |
    | 15-17 | reference position x_ref(t)               | m      |
    | 18-20 | reference velocity xd_ref(t)              | m/s    |
    | 21-23 | reference acceleration xdd_ref(t)         | m/s^2  |

    t = k dt is the time of the k-th control step (k = 0 after reset). The winding current is MuJoCo's
    state, which may pass the 5 A limit; the motors apply it clipped to +-5 A (the torque is
    clipped), and the energy term uses that applied current.

    ## Rewards
    ``reward = tracking + energy + effort``, each also in ``info``:

    | Term     | Value                                         | Weight kwarg      |
    |----------|-----------------------------------------------|-------------------|
    | tracking | -w_x abs(x_ref(t) - x(t)) after the step [m]  | ``tracking_weight`` (1/m) |
    | energy   | -w_E sum_steps sum_j u_j i_j h (eq 9) [J]     | ``energy_weight`` (1/J)   |
    | effort   | -w_u sum_j (u_j / u_max,j)^2                  | ``effort_weight``         |

    ## Starting State
    q0 solves the inverse kinematics of x0 from ``qpos0`` (q0 = 0 for the paper's x0 = (1, 1, 1) m)
    unless given; qd0 = J^+ xd_ref(-h/2), the minimum-norm velocity on the reference (eq 50).
    Then ``noise * N(0, 1)`` is added to every q and every qd (the core's one start rule,
    :mod:`arm4dof.envs.core.start`, drawn from the env's generator); currents start at 0.
    ``reset(options=...)`` accepts ``start_m``, ``end_m``, ``duration_s``, ``settle_s``, ``q0_rad``,
    ``qd0_rad_s`` and ``noise``; unknown keys, or options that are not a dict, raise ``ValueError``.
    A copy (``copy.deepcopy``) or an unpickled env is rebuilt from its constructor arguments
    (``EzPickle``, as Gymnasium's MuJoCo envs are), without the episode, state or generator: it starts
    un-reset, and its ``step`` raises ``ResetNeeded`` until ``reset()`` is called.

    ## Episode End
    Never terminated. Truncated after round((T + settle) / dt) steps, or as soon as the simulation
    diverges (NaN state, or MuJoCo's BADQPOS/BADQVEL/BADQACC warning): then ``info["diverged"]`` is
    True, and the rollout has reset the arm to ``qpos0`` at rest on the episode's clock, so the
    observation and reward of that step are those of the reset arm against x_ref(t). Write a state
    with :meth:`set_state`. ``info`` always holds ``tracking_error_m``,
    ``reward_tracking``, ``reward_energy``, ``reward_effort``, ``electrical_power_w`` (mean
    sum u i over the step), ``energy_j``, ``warnings`` (names of the MuJoCo warnings raised in the
    step), ``diverged`` and ``unreachable`` (the episode's x_k lies farther from the arm's base than
    its reach, so the tip cannot end there; also in ``reset``'s info).

    ## Arguments
    All keyword-only; ``gymnasium.make("Arm4DOF-v0", frame_skip=2, ...)``.

    | Parameter           | Default          | Description                                   |
    |---------------------|------------------|-----------------------------------------------|
    | ``model_path``      | ``None``         | MJCF file; ``None`` is the shipped arm         |
    | ``site``            | ``None``         | task site (``H``, else the model's only site)  |
    | ``joint_limits``    | ``"model"``      | ``"human"``: the paper's arm with AAOS ranges  |
    | ``attach_motors``   | ``None``         | datasheet TOML: dcmotors replace the actuators |
    | ``frame_skip``      | 1                | physics steps per control step; dt = 1 ms x frame_skip |
    | ``action``          | ``"voltage"``    | ``"voltage"`` or ``"torque"``                  |
    | ``start_m``         | ``None``         | x0 [m]: (1, 1, 1); another model's keyframe tip |
    | ``end_m``           | ``None``         | xk [m]: (1.2, 0.6, 1.1); else x0 + 0.2 m (1, 1, -1)/sqrt 3 (``default_end``) |
    | ``duration_s``      | 1.0              | T [s]                                          |
    | ``settle_s``        | 0.0              | extra time holding xk [s]                      |
    | ``q0_rad``          | ``None``         | initial q (default: inverse kinematics of x0)  |
    | ``reset_noise_scale`` | 0.0            | standard deviation of the noise on q0, qd0     |
    | ``normalize_action`` | ``False``       | action box [-1, 1], scaled to the limits        |
    | ``tracking_weight``, ``energy_weight``, ``effort_weight`` | 1, 0, 0 | reward weights |
    | ``render_mode``     | ``None``         | ``"rgb_array"`` or ``"depth_array"`` (offscreen) |
    | ``width``, ``height`` | 480, 480       | image size [px]                                |
    | ``camera``          | ``"reach"``      | camera name (``"reach"``, ``"top"``) or id     |

    ``metadata["render_fps"]`` is round(1 / dt).

    ## Version History
    * v1 (``Arm4DOF-v1``, :class:`~arm4dof.envs.gym.arm_env_v1.Arm4DOFEnvV1`): 100 Hz, [-1, 1] actions, registered
      ``max_episode_steps``, goal features, random reaches, a residual mode; v0 below is unchanged.
      Since v1 exists, ``gymnasium.make("arm4dof:Arm4DOF-v0")`` emits Gymnasium's own
      ``DeprecationWarning`` ("Arm4DOF-v0 is out of date"), as for any id with a newer version; v0's
      numbers did not change. Where warnings are errors (pytest ``-W error``, ``simplefilter("error")``),
      filter it: ``warnings.filterwarnings("ignore", ".*Arm4DOF-v0 is out of date", DeprecationWarning)``.
    * v0: Initial version (MuJoCo 4.0, Gymnasium 1.x, v5 conventions). Since arm4dof 0.2 the start
      noise is Gaussian with standard deviation ``reset_noise_scale`` (it was uniform), the
      campaigns' noise model; with the default 0 nothing changed.
    """

    metadata = {"render_modes": ["rgb_array", "depth_array"], "render_fps": 1000}

    def __init__(self, *, model_path: str | None = None, site: str | None = None, joint_limits: str = "model",
                 attach_motors: str | None = None, frame_skip: int = 1, action: str = "voltage",
                 start_m: ArrayLike | None = None, end_m: ArrayLike | None = None, duration_s: float = 1.0,
                 settle_s: float = 0.0, q0_rad: ArrayLike | None = None, reset_noise_scale: float = 0.0,
                 normalize_action: bool = False,
                 tracking_weight: float = 1.0, energy_weight: float = 0.0, effort_weight: float = 0.0,
                 render_mode: str | None = None, width: int = 480, height: int = 480,
                 camera: str | int = "reach") -> None:
        EzPickle.__init__(self, model_path=model_path, site=site, joint_limits=joint_limits,
                          attach_motors=attach_motors, frame_skip=frame_skip,
                          action=action, start_m=start_m,
                          end_m=end_m, duration_s=duration_s, settle_s=settle_s, q0_rad=q0_rad,
                          reset_noise_scale=reset_noise_scale, normalize_action=normalize_action,
                          tracking_weight=tracking_weight,
                          energy_weight=energy_weight, effort_weight=effort_weight, render_mode=render_mode,
                          width=width, height=height, camera=camera)
        _check_args(frame_skip, action, render_mode, self.metadata["render_modes"])
        self.model_source = source = ModelSource(path=model_path, site=site, joint_limits=joint_limits,
                                                 motors_file=attach_motors)
        self.model, site = source.build()
        self.robot = Robot(self.model, site=site)
        reach = model_reach(self.robot, paper=source.paper, start_m=start_m, end_m=end_m, duration_s=duration_s)
        self.bump_m = self.default_bump_m(reach["bump_m"])
        start_m, end_m, q0_rad = reach["start_m"], reach["end_m"], reach["q0_rad"] if q0_rad is None else q0_rad
        self.frame_skip, self.action_mode, self.render_mode = int(frame_skip), action, render_mode
        self.normalize_action = bool(normalize_action)
        self.weights = RewardWeights(tracking_weight, energy_weight, effort_weight)
        self._defaults = dict(start_m=start_m, end_m=end_m, duration_s=duration_s, settle_s=settle_s,
                              q0_rad=q0_rad, noise=reset_noise_scale)
        self._render_args = dict(width=int(width), height=int(height), camera=camera)
        _check_render_args(self.model, render_mode, self._render_args)
        self.metadata = {**type(self).metadata, "render_fps": int(round(1.0 / self.dt))}
        self._setup_spaces()
        self.scoring = Scoring(self.robot.state_layout, self._slices, self.weights, self._u_max, self.dt)
        self.stepper = DataStepper(self.model, self.robot)
        self.data = self.stepper.data
        self.policy = self.make_policy(1)
        self.rollout: Rollout | None = None
        self._task_memo: tuple[tuple, ReachTask] | None = None
        self._renderer: OffscreenRenderer | None = None
        self.reset()  # validates the defaults now
        self._ready = False  # until the caller's own reset succeeds (Gymnasium's wrappers mark it before)

    def _setup_spaces(self) -> None:
        nv, nu = self.model.nv, self.model.nu
        #: Physical action = offset + scale * normalised action (affine map of [-1, 1] onto the limits).
        self.action_space, self.action_scale, self.action_offset = action_box(self.robot, self.action_mode,
                                                                              self.normalize_action)
        self._low, self._high = self.action_space.low.astype(float), self.action_space.high.astype(float)
        self._action_shape = self.action_space.shape
        self._u_max = np.max(np.abs(self.robot.ctrlrange_v), axis=1)
        self.observation_space = observation_space(nv, nu)
        self._slices = observation_slices(nv, nu)

    #: Whether the env truncates an episode after its ``n_steps`` (v0); v1 leaves that to ``TimeLimit``.
    truncates_itself = True
    #: The b of eq 90 [m] of every episode's reach (:meth:`default_bump_m`).
    bump_m = PAPER_BUMP_M

    def default_bump_m(self, model_bump_m: tuple[float, float, float]) -> tuple[float, float, float]:
        """The b of eq 90 of this env's reaches, given the model's (eq 90's for the paper's arm, else 0)."""
        return model_bump_m

    def make_policy(self, batch_size: int):
        """The rollout's policy for ``batch_size`` simulations: the agent's action (v1 adds the residual mode)."""
        return ActionPolicy(self.robot, batch_size, self.action_mode)

    def episode_options(self, rng: np.random.Generator, options: Any) -> Any:
        """The reset options of an episode, drawn from ``rng`` where the task draws (v1's random reaches)."""
        return options

    def score(self, rollout: Rollout, energy_j: NDArray, voltage_v: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """Observation ``(B, D)``, reward ``(B,)`` and info table of ``rollout``'s current state
        (:class:`~arm4dof.envs.gym.task.Scoring`)."""
        return self.scoring(*rollout.observe(), energy_j, voltage_v)

    def extra_info(self, obs: NDArray) -> dict[str, NDArray]:
        """Info entries ``(B,)`` beyond the score table's (none in v0)."""
        return {}

    @property
    def dt(self) -> float:
        """Control period [s]: ``timestep * frame_skip``."""
        return self.model.opt.timestep * self.frame_skip

    def physical_action(self, action: Any, shape: tuple[int, ...]) -> NDArray:
        """The action validated, clipped to the box and mapped to volts or newton metres."""
        a = np.minimum(np.maximum(check_action(action, shape), self._low), self._high)
        return self.action_offset + self.action_scale * a if self.normalize_action else a

    def episode_task(self, ep: Episode) -> ReachTask:
        """The core task of an episode: its reach, run for its ``n_steps`` control periods (the last
        episode's task again when the reach and start are the same; a task does not change)."""
        key = ep.task_key()
        if self._task_memo is not None and self._task_memo[0] == key:
            return self._task_memo[1]
        task = ReachTask(timestep_s=self.model.opt.timestep, start_m=ep.start_m, end_m=ep.end_m,
                         duration_s=ep.duration_s, horizon_s=ep.n_steps * self.dt, q0_rad=ep.q0_rad,
                         qd0_rad_s=ep.qd0_rad_s, bump_m=self.bump_m)
        self._task_memo = (key, task)
        return task

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[NDArray, dict[str, Any]]:
        """Start an episode; see the class docstring for ``options``.

        Raises:
            UsageError: On bad ``options``, a start out of reach, or a model whose timestep changed since the
                env was made (:meth:`check_timestep`); the env is left as it was (the
                episode of the last reset that succeeded goes on; with none, ``step`` raises ``ResetNeeded``).
            gymnasium.error.ClosedEnvironmentError: After :meth:`close`.
        """
        self._check_open()
        self.check_timestep()
        super().reset(seed=seed)
        options = self.episode_options(self.np_random, options)
        ep = plan_episode(self.model.nv, self._defaults, options, self.dt, timestep_s=self.model.opt.timestep)
        rollout = Rollout(self.stepper, self.episode_task(ep), self.policy, noise=StartNoise(ep.noise, ep.noise),
                          rngs=[self.np_random])
        rollout.start()  # raises (an unreachable start, say) before the env changes
        self.rollout, self.episode, self._k, self._ready = rollout, ep, 0, True
        self._unreachable = bool(rollout.task.unreachable(self.robot)[0])
        obs, _, table = self.score(self.rollout, np.zeros(1), np.zeros((1, self.model.nu)))
        extra = {k: float(v[0]) for k, v in self.extra_info(obs).items()}
        return obs[0], {"tracking_error_m": float(table[0, INFO_KEYS.index("tracking_error_m")]), **extra,
                        "n_steps": ep.n_steps, "unreachable": self._unreachable}

    def set_state(self, qpos: ArrayLike, qvel: ArrayLike) -> None:
        """Set the joint angles [rad] and velocities [rad/s] (currents kept), as Gymnasium's MuJoCo
        environments do; write the state through this, not into ``data``, so the next step sees it."""
        self._check_open()
        qpos, qvel = np.asarray(qpos, dtype=float), np.asarray(qvel, dtype=float)
        if qpos.shape != (self.model.nq,) or qvel.shape != (self.model.nv,) or not (
                np.isfinite(qpos).all() and np.isfinite(qvel).all()):
            raise UsageError(f"qpos and qvel must be {self.model.nq} and {self.model.nv} finite numbers")
        d = self.data
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(self.model, d)
        self.rollout.invalidate()

    def step(self, action: Any) -> tuple[NDArray, float, bool, bool, dict[str, Any]]:
        """Hold the action for ``frame_skip`` physics steps of the rollout; observe the new state.

        Raises:
            ActionError: On a wrong shape, NaN or inf, or a bool, complex or text dtype.
            gymnasium.error.ResetNeeded: Before a reset succeeded (Gymnasium's wrappers count one that raised).
            gymnasium.error.ClosedEnvironmentError: After :meth:`close`.
        """
        if not self._ready:
            self._check_ready()
        self.policy.set(self.physical_action(action, self._action_shape)[None])
        energy, warned = control_period(self.rollout, self.frame_skip)
        self._k += 1
        obs, _, table = self.score(self.rollout, energy, self.stepper.ctrl)
        diverged = bool(self.rollout.diverged[0])  # the rollout reset it: obs is of a finite state
        row = table[0].tolist()
        info = dict(zip(INFO_KEYS, row))  # the row's last entry, past the keys, is the reward
        info.update((k, float(v[0])) for k, v in self.extra_info(obs).items())
        info["warnings"] = tuple(WARNING_NAMES[i] for i in np.flatnonzero(warned[0])) if warned is not None else ()
        info["diverged"], info["unreachable"] = diverged, self._unreachable
        truncated = diverged or (self.truncates_itself and self._k >= self.episode.n_steps)
        return obs[0], row[-1], False, truncated, info

    def render(self) -> NDArray | None:
        """The current frame: RGB ``(H, W, 3)`` uint8 or depth ``(H, W)`` float32 [m]."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' to make()")
            return None
        if self._renderer is None:
            self._renderer = OffscreenRenderer(self.model, **self._render_args)
        return self._renderer.render(self.data, depth=self.render_mode == "depth_array")

    def check_timestep(self) -> None:
        """Raise :class:`UsageError` if the model's ``opt.timestep`` is no longer the h the env was made for:
        its robot (motor inversion, h D of eq 53), control period ``dt`` and episode plans are for that h."""
        h, now = self.robot.timestep_s, self.model.opt.timestep
        if now != h:
            raise UsageError(f"the model's timestep is {now} s, but this env was made for {h} s (its robot, its "
                             f"control period dt = {self.dt} s and its episodes are for that h): set it back, or "
                             "make a new env with a model of this timestep")

    def _check_open(self) -> None:
        if self.stepper is None:
            raise ClosedEnvironmentError("the env is closed: make a new one")

    def _check_ready(self) -> None:
        self._check_open()
        raise ResetNeeded("call reset() before step(): no reset has succeeded yet on this env (a copied or "
                          "unpickled environment starts un-reset: it is rebuilt from its arguments)")

    def close(self) -> None:
        """Free the renderer and the simulation (idempotent); step and reset then raise
        ``ClosedEnvironmentError``."""
        self._ready, self.stepper = False, None
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _check_args(frame_skip: Any, action: Any, render_mode: Any, render_modes: list[str]) -> None:
    """Refuse a ``frame_skip`` that is not an integer >= 1, an ``action`` not in ``ACTION_MODES`` and a
    ``render_mode`` that is neither None nor one of ``render_modes``, naming the argument."""
    if not is_int(frame_skip) or frame_skip < 1:
        raise UsageError(f"frame_skip must be an integer >= 1, got {frame_skip!r}")
    if action not in ACTION_MODES:
        raise UsageError(f"action must be one of {ACTION_MODES}, got {action!r}")
    if render_mode is not None and render_mode not in render_modes:
        raise UsageError(f"render_mode must be None or one of {render_modes}")


def _check_render_args(model: mujoco.MjModel, render_mode: str | None, render_args: dict[str, Any]) -> None:
    """Check the image size and camera of ``render_args`` against ``model`` now, unless the env is unrendered
    and asks for the default camera ``"reach"`` that the model lacks (such a model runs unrendered)."""
    no_default_camera = render_args["camera"] == "reach" and mujoco.mj_name2id(
        model, mujoco.mjtObj.mjOBJ_CAMERA, "reach") < 0
    if render_mode is not None or not no_default_camera:
        OffscreenRenderer.check_args(model, **render_args)

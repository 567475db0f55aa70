"""``Arm4DOF-v0`` as one vector environment on ``mujoco.batch.Batch`` (C threads, no subprocesses).

``gymnasium.make_vec("arm4dof:Arm4DOF-v0", n)`` (or ``vectorization_mode="vector_entry_point"``)
returns a :class:`BatchedArm4DOFEnv`. It gives exactly the observations of
``make_vec(..., vectorization_mode="sync")`` for the same seeds and actions:

* each sub-environment has its own generator, seeded ``seed + i`` like ``SyncVectorEnv``,
  and its episode is drawn by the same :func:`arm4dof.envs.gym.task.plan_episode` code;
* ``Batch.step(stage=mjSTAGE_VEL)`` is ``mj_step`` followed by the position and velocity
  stages, i.e. the single environment's ``mj_step2`` + ``mj_step1``, bit for bit;
* autoreset is ``NEXT_STEP``, as in ``SyncVectorEnv``: the step after a sub-environment
  ends resets it (its action is ignored, reward 0, not done).

Observations, rewards and info come from the same functions over the batch axis
(:mod:`arm4dof.envs.gym.task`) and the same rollout code as the single environment.
``info["warnings"]`` is an
``(n, mjNWARNING)`` bool array (columns :data:`arm4dof.envs.gym.task.WARNING_NAMES`) instead of names.
Rendering is not supported: use the sync vector env for pixels.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from gymnasium.error import ClosedEnvironmentError, ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from arm4dof.controllers.errors import is_int
from arm4dof.envs.core import BatchStepper, ReachTask, Rollout, StartNoise
from arm4dof.envs.core.memory import check_count
from arm4dof.envs.core.start import start_angles
from arm4dof.envs.gym.arm_env import Arm4DOFEnv
from arm4dof.envs.gym.arm_env_v1 import Arm4DOFEnvV1
from arm4dof.envs.gym.control_period import control_period
from arm4dof.envs.gym.task import INFO_KEYS, WARNING_NAMES, Episode, plan_episode, reset_options
from arm4dof.errors import UsageError

__all__ = ["BatchedArm4DOFEnv", "BatchedArm4DOFEnvV1", "BYTES_PER_ENV", "check_num_envs"]

#: Memory of one sub-environment [bytes]: its ``MjData`` in the batch, its rollout state and policy.
#: Measured: 180 kB of RSS per env after a step of ``make_vec(..., 4000)`` (v0, v1 and residual
#: alike; 246 kB of peak RSS per env, the interpreter included); rounded up.
BYTES_PER_ENV = 250_000


def check_num_envs(num_envs: Any, extra_bytes_per_env: int = 0, what: str = "num_envs") -> int:
    """``num_envs`` as an int, or :class:`UsageError` for anything but an integer >= 1, and, before
    anything is allocated, for a batch (at :data:`BYTES_PER_ENV` plus ``extra_bytes_per_env`` each)
    larger than the memory available (:func:`~arm4dof.envs.core.memory.available_memory_bytes`)."""
    return check_count(num_envs, what, BYTES_PER_ENV + extra_bytes_per_env, "envs")


def _episode_limit(value: Any) -> int | None:
    """``max_episode_steps`` of ``make_vec`` (None: no limit), or :class:`UsageError`."""
    if value is None:
        return None
    if not is_int(value) or value < 1:
        raise UsageError(f"max_episode_steps must be an integer >= 1 or None, got {value!r}")
    return int(value)


class BatchedArm4DOFEnv(VectorEnv):
    """``num_envs`` arms in one rollout on MuJoCo's batch API.

    Args:
        num_envs: Number of sub-environments; more than the memory available holds
            (:data:`BYTES_PER_ENV` each) is a :class:`UsageError` before anything is allocated.
        nthread: C threads of the batch; 0 uses every CPU.
        max_episode_steps: Truncate every episode after this many steps (``make_vec`` passes the
            registered one, as ``TimeLimit`` does for the single env); None: no limit of its own.
        **env_kwargs: Keyword arguments of :attr:`env_class` (``render_mode`` must be ``None``).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}
    #: The single environment whose episodes, spaces and scores the batch runs.
    env_class = Arm4DOFEnv

    def __init__(self, num_envs: int = 1, *, nthread: int = 0, max_episode_steps: int | None = None,
                 **env_kwargs: Any) -> None:
        num_envs = check_num_envs(num_envs)
        if env_kwargs.get("render_mode") is not None:
            raise UsageError("the batched env does not render; use vectorization_mode='sync' for pixels")
        self.max_episode_steps = _episode_limit(max_episode_steps)
        self.env = self.env_class(**env_kwargs)  # prototype: spaces, defaults, reward weights
        self.robot, self.model = self.env.robot, self.env.model
        self.num_envs, self.render_mode = int(num_envs), None
        self.single_action_space = self.env.action_space
        self.single_observation_space = self.env.observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.metadata = {**self.metadata, "render_fps": self.env.metadata["render_fps"]}
        n = self.num_envs
        self.stepper = BatchStepper(self.model, n, nthread=nthread, robot=self.robot)
        self.policy = self.env.make_policy(n)
        ep = plan_episode(self.model.nv, self.env._defaults, None, self.dt, timestep_s=self.model.opt.timestep)
        self.task = ReachTask(timestep_s=self.model.opt.timestep, batch_size=n, start_m=ep.start_m,
                              end_m=ep.end_m, duration_s=ep.duration_s, horizon_s=ep.n_steps * self.dt,
                              bump_m=self.env.bump_m)
        self.rollout = Rollout(self.stepper, self.task, self.policy,
                               rngs=[seeding.np_random(None)[0] for _ in range(n)])
        self._noise = np.zeros(n)
        self._k, self._n_steps = np.zeros(n, dtype=np.int64), np.ones(n, dtype=np.int64)
        self._autoreset = np.zeros(n, dtype=bool)
        self._seeded = np.zeros(n, dtype=bool)
        self._unreachable = np.zeros(n, dtype=bool)
        self._started = np.zeros(n, dtype=bool)  # reset at least once: step needs every one started
        self._all_started = False

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return self.env.dt

    def _seeds(self, seed: int | list[int | None] | None) -> list[int | None]:
        """One seed (or None) per sub-environment: ``seed + i`` for an int, as SyncVectorEnv does.

        Raises:
            UsageError: For a seed that is not None, a non-negative int or a list of one per sub-environment.
        """
        if seed is None:
            return [None] * self.num_envs
        if is_int(seed):
            seeds: list[int | None] = [int(seed) + i for i in range(self.num_envs)]
        elif isinstance(seed, (list, tuple, np.ndarray)) and len(seed) == self.num_envs:
            seeds = list(seed)
        else:
            got = f"{len(seed)} seeds" if isinstance(seed, (list, tuple, np.ndarray)) else repr(seed)
            raise UsageError(f"seed must be None, an int or a list of {self.num_envs} seeds, got {got}")
        bad = [s for s in seeds if s is not None and not (is_int(s) and s >= 0)]
        if bad:
            raise UsageError(f"a seed must be None or an int >= 0, got {bad[0]!r}")
        return [None if s is None else int(s) for s in seeds]  # Gymnasium's generators take Python ints only

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
              ) -> tuple[NDArray, dict[str, Any]]:
        """Reset every sub-environment (or those in ``options["reset_mask"]``), as SyncVectorEnv does."""
        self._check_open()
        self.env.check_timestep()
        opts = reset_options(options)
        mask = np.asarray(opts.pop("reset_mask", np.ones(self.num_envs, dtype=bool)), dtype=bool)
        if mask.shape != (self.num_envs,):
            raise UsageError(f"reset_mask must have shape ({self.num_envs},), got {mask.shape}")
        ids = np.flatnonzero(mask)
        for i, s in zip(ids, np.asarray(self._seeds(seed), dtype=object)[ids]):
            if s is not None or not self._seeded[i]:
                self.rollout.rngs[i] = seeding.np_random(s)[0]
                self._seeded[i] = True
        self._reset_ids(ids, opts)
        self._autoreset[ids], self._started[ids] = False, True
        self._all_started = bool(self._started.all())
        obs, _, table = self.env.score(self.rollout, np.zeros(self.num_envs), self.stepper.ctrl)
        info = {"tracking_error_m": table[:, INFO_KEYS.index("tracking_error_m")].copy(), **self.env.extra_info(obs),
                "n_steps": self._n_steps.copy(), "unreachable": self._unreachable.copy()}
        return obs, {**info, **{f"_{k}": mask.copy() for k in info}}

    def _reset_ids(self, ids: NDArray, options: dict[str, Any] | None) -> None:
        """New episodes for ``ids`` (each from its own generator), started by the rollout."""
        if ids.size == 0:
            return
        # one options dict for every id, so qd0_rad_s is given for all of them or for none
        eps = [self._plan(self.env.episode_options(self.rollout.rngs[i], options)) for i in ids]
        stack = lambda name: np.stack([getattr(ep, name) for ep in eps])  # noqa: E731
        self.task.set_members(ids, start_m=stack("start_m"), end_m=stack("end_m"), duration_s=stack("duration_s"),
                              horizon_s=stack("n_steps") * self.dt, q0_rad=stack("q0_rad"),
                              qd0_rad_s=None if eps[0].qd0_rad_s is None else stack("qd0_rad_s"))
        self._noise[ids], self._n_steps[ids] = stack("noise"), stack("n_steps")
        self._k[ids] = 0
        self.rollout.noise = StartNoise(self._noise, self._noise)
        self.rollout.start(ids)
        self._unreachable[ids] = self.task.unreachable(self.robot)[ids]

    def step(self, actions: Any) -> tuple[NDArray, NDArray, NDArray, NDArray, dict[str, Any]]:
        """Step every running sub-environment; reset those that ended in the previous step.

        Raises:
            gymnasium.error.ResetNeeded: Before every sub-environment was reset once.
            gymnasium.error.ClosedEnvironmentError: After :meth:`close`.
        """
        self._check_open()
        if not self._all_started:
            raise ResetNeeded(f"call reset() before step(): sub-environments {np.flatnonzero(~self._started).tolist()} "
                              "were never reset")
        u = self.env.physical_action(actions, self.action_space.shape)
        resetting = self._autoreset.copy()
        restarted = np.flatnonzero(resetting)
        self._reset_ids(restarted, None)
        active = ~resetting
        self.policy.set(u)
        energy, warned = control_period(self.rollout, self.env.frame_skip, active)
        if restarted.size:  # the period's controls also ran the criterion on their held start: restart it again
            self.policy.reset(restarted)
        self._k[active] += 1
        obs, reward, table = self.env.score(self.rollout, energy, self.stepper.ctrl)
        diverged = self.rollout.diverged & active  # the rollout reset them: obs is of finite states
        reward = np.where(active, reward, 0.0)
        infos = {k: np.where(active, table[:, j], 0.0) for j, k in enumerate(INFO_KEYS)}
        infos.update((k, np.where(active, v, 0.0)) for k, v in self.env.extra_info(obs).items())
        ended = self._k >= self._n_steps if self.env.truncates_itself else np.zeros(self.num_envs, dtype=bool)
        if self.max_episode_steps is not None:
            ended |= self._k >= self.max_episode_steps
        truncated = active & (diverged | ended)
        self._autoreset = truncated.copy()
        if warned is None:
            warned = np.zeros((self.num_envs, len(WARNING_NAMES)), dtype=bool)
        infos["warnings"], infos["diverged"], infos["unreachable"] = warned, diverged, self._unreachable.copy()
        for key in list(infos):
            infos[f"_{key}"] = active.copy()
        return obs, reward, np.zeros(self.num_envs, dtype=bool), truncated, infos

    def _plan(self, options: Any) -> Episode:
        """One sub-environment's episode, its start angles solved (the start rule's IK, remembered):
        an unreachable start raises before anything changes."""
        ep = plan_episode(self.model.nv, self.env._defaults, options, self.dt, timestep_s=self.model.opt.timestep)
        return ep if ep.q0_rad is not None else replace(ep, q0_rad=start_angles(self.robot, ep.start_m))

    def _check_open(self) -> None:
        if self.rollout is None:
            raise ClosedEnvironmentError("the env is closed: make a new one")

    def close_extras(self, **kwargs: Any) -> None:
        """Drop the batch (its threads and buffers go with it); step and reset then raise
        ``ClosedEnvironmentError``."""
        self.stepper = self.rollout = None


class BatchedArm4DOFEnvV1(BatchedArm4DOFEnv):
    """``Arm4DOF-v1`` on one batch (:class:`~arm4dof.envs.gym.arm_env_v1.Arm4DOFEnvV1`); ``make_vec`` passes the
    registered ``max_episode_steps``, at which every sub-environment truncates."""

    env_class = Arm4DOFEnvV1

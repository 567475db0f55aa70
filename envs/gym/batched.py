"""``Arm4DOF-v0`` as one vector environment on ``mujoco.batch.Batch`` (C threads, no subprocesses).

``gymnasium.make_vec("Arm4DOF-v0", n)`` (or ``vectorization_mode="vector_entry_point"``)
returns a :class:`BatchedArm4DOFEnv`. It gives exactly the observations of
``make_vec(..., vectorization_mode="sync")`` for the same seeds and actions:

* each sub-environment has its own generator, seeded ``seed + i`` like ``SyncVectorEnv``,
  and its episode is drawn by the same :func:`arm4dof.envs.gym.task.plan_episode` code;
* ``Batch.step(stage=mjSTAGE_VEL)`` is ``mj_step`` followed by the position and velocity
  stages, i.e. the single environment's ``mj_step2`` + ``mj_step1``, bit for bit;
* autoreset is ``NEXT_STEP``, as in ``SyncVectorEnv``: the step after a sub-environment
  ends resets it (its action is ignored, reward 0, not done).

Rewards and info agree to rounding (sums are vectorised here). ``info["warnings"]`` is an
``(n, mjNWARNING)`` bool array (columns :data:`arm4dof.envs.gym.task.WARNING_NAMES`) instead of names.
Rendering is not supported: use the sync vector env for pixels.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from mujoco import batch as mjbatch
from numpy.typing import NDArray

from arm4dof.controllers.motor import torque_to_voltage
from arm4dof.controllers.state import BATCH_FIELDS, State

from arm4dof.envs.gym.arm_env import Arm4DOFEnv, check_action
from arm4dof.envs.gym.task import DIVERGENCE_WARNINGS, plan_episode
from arm4dof.envs.core.trajectory import PAPER_BUMP_M, HumanLikeReach

__all__ = ["BatchedArm4DOFEnv"]


class BatchedArm4DOFEnv(VectorEnv):
    """``num_envs`` arms stepped together by MuJoCo's batch API.

    Args:
        num_envs: Number of sub-environments.
        nthread: C threads of the batch; 0 uses every CPU.
        **env_kwargs: Keyword arguments of :class:`~arm4dof.envs.gym.arm_env.Arm4DOFEnv`
            (``render_mode`` must be ``None``).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, *, nthread: int = 0, **env_kwargs: Any) -> None:
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if env_kwargs.get("render_mode") is not None:
            raise ValueError("the batched env does not render; use vectorization_mode='sync' for pixels")
        env_kwargs.pop("max_episode_steps", None)
        self.env = Arm4DOFEnv(**env_kwargs)  # prototype: spaces, episode planner, reward
        self.robot, self.model = self.env.robot, self.env.model
        self.num_envs, self.render_mode = int(num_envs), None
        self.single_action_space = self.env.action_space
        self.single_observation_space = self.env.observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.metadata = {**self.metadata, "render_fps": self.env.metadata["render_fps"]}
        self.batch = mjbatch.Batch(self.model, self.num_envs, nthread, persistent=True)
        self._f = {name: self.batch.bind(name) for name in BATCH_FIELDS}  # before the first call
        self._ctrl = self.batch.bind("ctrl")
        n = self.num_envs
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._k, self._n_steps = np.zeros(n, dtype=np.int64), np.ones(n, dtype=np.int64)
        self._start, self._end = np.zeros((n, 3)), np.zeros((n, 3))
        self._duration = np.ones(n)
        self._reach: HumanLikeReach | None = None
        self._autoreset = np.zeros(n, dtype=bool)
        self._div_cols = np.array(sorted(DIVERGENCE_WARNINGS))

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return self.env.dt

    def _seeds(self, seed: int | list[int | None] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, (int, np.integer)):
            return [int(seed) + i for i in range(self.num_envs)]
        if len(seed) != self.num_envs:
            raise ValueError(f"seed must be None, an int or {self.num_envs} seeds, got {len(seed)}")
        return list(seed)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
              ) -> tuple[NDArray, dict[str, Any]]:
        """Reset every sub-environment (or those in ``options["reset_mask"]``), as SyncVectorEnv does."""
        opts = dict(options or {})
        mask = np.asarray(opts.pop("reset_mask", np.ones(self.num_envs, dtype=bool)), dtype=bool)
        if mask.shape != (self.num_envs,):
            raise ValueError(f"reset_mask must have shape ({self.num_envs},), got {mask.shape}")
        ids = np.flatnonzero(mask)
        for i, s in zip(ids, np.asarray(self._seeds(seed), dtype=object)[ids]):
            if s is not None or self._rngs[i] is None:
                self._rngs[i] = seeding.np_random(s)[0]
        self._reset_ids(ids, opts)
        self._autoreset[ids] = False
        obs = self._obs()
        return obs, {"n_steps": self._n_steps.copy(), "_n_steps": mask.copy()}

    def _reset_ids(self, ids: NDArray, options: dict[str, Any] | None) -> None:
        """Draw new episodes for ``ids`` (each from its own generator) and set their state."""
        if ids.size == 0:
            return
        q0, qd0 = np.zeros((ids.size, self.model.nq)), np.zeros((ids.size, self.model.nv))
        for j, i in enumerate(ids):
            ep = plan_episode(self.robot, self.env._scratch, self.env._defaults, options, self._rngs[i], self.dt)
            q0[j], qd0[j] = ep.q0_rad, ep.qd0_rad_s
            self._start[i], self._end[i] = ep.reach.start_m, ep.reach.end_m
            self._duration[i], self._n_steps[i] = ep.reach.duration_s, ep.n_steps
        self._k[ids] = 0
        self._reach = HumanLikeReach(self._start, self._end, self._duration, PAPER_BUMP_M)
        self.batch.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE)
        self._f["qpos"][ids], self._f["qvel"][ids] = q0, qd0
        self.batch.forward(ids)

    def _obs(self) -> NDArray:
        env, f = self.env, self._f
        sl = env._slices
        obs = np.empty((self.num_envs,) + env.observation_space.shape)
        obs[:, sl["q_rad"]] = f["qpos"][:, self.robot.qpos_index]
        obs[:, sl["qd_rad_s"]] = f["qvel"]
        obs[:, sl["current_a"]] = self.robot.currents(f["act"])
        obs[:, sl["tip_m"]] = f["site_xpos"][:, self.robot.site_id]
        t = np.minimum(self._k, self._n_steps) * self.dt
        obs[:, sl["x_ref_m"].start:] = np.concatenate(self._reach(t), axis=-1)
        return obs

    def _voltages(self, actions: Any) -> NDArray:
        env = self.env
        a = check_action(actions, self.action_space.shape)
        a = np.minimum(np.maximum(a, env._low), env._high)
        if env.normalize_action:
            a = env.action_offset + env.action_scale * a
        if env.action_mode == "voltage":
            return a
        return torque_to_voltage(self.robot, State.from_batch(self.robot, self._f), a).voltage_v

    def step(self, actions: Any) -> tuple[NDArray, NDArray, NDArray, NDArray, dict[str, Any]]:
        """Step every running sub-environment; reset those that ended in the previous step."""
        u = self._voltages(actions)
        resetting = self._autoreset.copy()
        self._reset_ids(np.flatnonzero(resetting), None)
        active = ~resetting
        self._ctrl[active] = u[active]
        warn0 = self.batch.warning[:, :, 1].copy()
        failed = np.zeros(self.num_envs, dtype=bool)
        energy = np.zeros(self.num_envs)
        h = self.model.opt.timestep
        for _ in range(self.env.frame_skip):
            try:
                self.batch.step(active, stage=mujoco.mjtStage.mjSTAGE_VEL)
            except mjbatch.SimulationError as exc:
                failed[np.asarray(exc.ids)] = True
            energy += h * np.sum(u * self.robot.currents(self._f["act"]), axis=-1)
        self._k[active] += 1
        obs = self._obs()
        warned = (self.batch.warning[:, :, 1] != warn0) & active[:, None]
        diverged = (warned[:, self._div_cols].any(axis=1) | ~np.isfinite(obs).all(axis=1) | failed) & active
        if diverged.any():
            space = self.single_observation_space
            obs[diverged] = np.clip(np.nan_to_num(obs[diverged]), space.low, space.high)
        return self._finish(obs, u, energy * active, active, diverged, warned)

    def _finish(self, obs: NDArray, u: NDArray, energy: NDArray, active: NDArray, diverged: NDArray,
                warned: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray, dict[str, Any]]:
        sl = self.env._slices
        err_vec = obs[:, sl["x_ref_m"]] - obs[:, sl["tip_m"]]
        error = np.sqrt(np.sum(err_vec * err_vec, axis=-1))
        terms = self.env.weights.terms(error, energy, u / self.env._u_max)
        terms = tuple(np.where(active, t, 0.0) for t in terms)
        truncated = active & (diverged | (self._k >= self._n_steps))
        terminated = np.zeros(self.num_envs, dtype=bool)
        self._autoreset = truncated | terminated
        infos: dict[str, Any] = {
            "tracking_error_m": error, "reward_tracking": terms[0], "reward_energy": terms[1],
            "reward_effort": terms[2], "electrical_power_w": energy / self.dt, "energy_j": energy,
            "warnings": warned, "diverged": diverged}
        for key in list(infos):
            infos[f"_{key}"] = active.copy()
        return obs, terms[0] + terms[1] + terms[2], terminated, truncated, infos

    def close_extras(self, **kwargs: Any) -> None:
        """Drop the batch (its threads and buffers go with it)."""
        self._f.clear()
        self.batch = None

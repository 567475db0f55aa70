"""Stable-Baselines3's ``VecEnv`` over the batched env: N training envs step in one ``mujoco.batch.Batch``.

Needs the ``[rl]`` extra (``pip install 'arm4dof[rl]'``). :class:`BatchVecEnv` wraps a
:class:`~arm4dof.envs.gym.batched.BatchedArm4DOFEnv` (Gymnasium's vector API, NEXT_STEP
autoreset) in SB3's conventions: a sub-environment that ends is reset in the same step, its
last observation is ``infos[i]["terminal_observation"]``, ``infos[i]["TimeLimit.truncated"]``
says it was truncated, and ``seed()`` / ``set_options()`` apply at the next ``reset()``.

Example::

    vec = BatchVecEnv(gymnasium.make_vec("arm4dof:Arm4DOF-v1", 16, task="random"))
    model = stable_baselines3.PPO("MlpPolicy", VecMonitor(vec)).learn(10_000)
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from arm4dof.envs.gym.batched import BatchedArm4DOFEnv
from arm4dof.envs.gym.task import INFO_KEYS
from arm4dof.errors import UsageError

__all__ = ["BatchVecEnv", "INFO_FORWARDED"]

#: Per-step info entries forwarded to SB3's per-env info dicts (floats).
INFO_FORWARDED = (*INFO_KEYS, "goal_error_m")


def _option_groups(options: list[dict[str, Any]], num_envs: int) -> list[tuple[dict[str, Any], NDArray]]:
    """SB3's per-env reset options as (options, mask of the envs that have them), one per distinct dict."""
    groups: list[tuple[dict[str, Any], NDArray]] = []
    for i, opts in enumerate(options):
        opts = dict(opts or {})
        for given, mask in groups:
            if given.keys() == opts.keys() and all(np.array_equal(given[k], opts[k]) for k in opts):
                mask[i] = True
                break
        else:
            mask = np.zeros(num_envs, dtype=bool)
            mask[i] = True
            groups.append((opts, mask))
    return groups


class BatchVecEnv(VecEnv):
    """SB3 ``VecEnv`` of one batched env.

    Args:
        env: The batched env (``gymnasium.make_vec("arm4dof:Arm4DOF-v1", n)``); its ``max_episode_steps``
            truncates episodes.

    Raises:
        UsageError: If ``env`` is not a :class:`~arm4dof.envs.gym.batched.BatchedArm4DOFEnv`.
    """

    def __init__(self, env: Any) -> None:
        batched = getattr(env, "unwrapped", env)
        if not isinstance(batched, BatchedArm4DOFEnv):
            raise UsageError(f"BatchVecEnv wraps the batched arm4dof env, got {type(env).__name__}")
        self.venv = batched
        super().__init__(batched.num_envs, batched.single_observation_space, batched.single_action_space)
        self._actions: NDArray | None = None

    def reset(self) -> NDArray:
        """Reset every sub-environment with the seeds and options set since the last reset (each its own:
        one batched reset per distinct options dict, masked to the envs that have it)."""
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        self.reset_infos = [{} for _ in range(self.num_envs)]
        for options, mask in _option_groups(self._options, self.num_envs):
            obs, info = self.venv.reset(seed=seeds, options={**options, "reset_mask": mask})
            for i in np.flatnonzero(mask):
                self.reset_infos[i] = self._row(info, i)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: NDArray) -> None:
        self._actions = actions

    def step_wait(self) -> tuple[NDArray, NDArray, NDArray, list[dict[str, Any]]]:
        """Step all; those that ended are reset at once (their terminal observation is in ``infos``)."""
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        done = terminated | truncated
        infos = [self._row(info, i) for i in range(self.num_envs)]
        ended = np.flatnonzero(done)
        if ended.size:
            for i in ended:
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            new_obs, reset_info = self.venv.reset(options={"reset_mask": done})
            obs = np.where(done[:, None], new_obs, obs)
            for i in ended:
                self.reset_infos[i] = self._row(reset_info, i)
        return obs, reward.astype(np.float32), done, infos

    @staticmethod
    def _row(info: dict[str, Any], i: int) -> dict[str, Any]:
        return {k: float(info[k][i]) for k in INFO_FORWARDED if k in info}

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The single env's attribute (every sub-environment shares it)."""
        return [getattr(self.venv.env, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise UsageError("the sub-environments of one batch share their attributes: make a new env instead")

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        return [getattr(self.venv.env, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[NDArray | None]:
        return [None] * self.num_envs

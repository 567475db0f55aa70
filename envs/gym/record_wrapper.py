"""``RecordMcap``: a Gymnasium wrapper that logs each episode of ``Arm4DOF-v0`` to its own MCAP file."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from arm4dof.envs.logs import foxglove as fx
from arm4dof.envs.logs.recorder import Recorder, _quat_of
from arm4dof.envs.logs.provenance import run_metadata
from arm4dof.envs.gym.task import observation_slices

__all__ = ["RecordMcap", "sample_from_env"]


def sample_from_env(env: Any, obs: np.ndarray) -> fx.StepSample:
    """The sample of an ``Arm4DOFEnv`` after ``reset`` or ``step`` (kinematics current at ``data.time``).

    The voltage is the one held over the last period (``data.ctrl``), the torque the motors'
    joint torque of the last physics step (``qfrc_actuator``), the current ``data.act``.
    """
    m, d, robot = env.model, env.data, env.robot
    sl = observation_slices(m.nv, m.nu)
    return fx.StepSample(time_s=float(d.time), q_rad=obs[sl["q_rad"]], qd_rad_s=obs[sl["qd_rad_s"]],
                         torque_nm=d.qfrc_actuator[robot.act_dof].copy(), voltage_v=d.ctrl.copy(),
                         current_a=obs[sl["current_a"]], tip_m=obs[sl["tip_m"]], ref_m=obs[sl["x_ref_m"]],
                         tip_quat=_quat_of(d.site_xmat[robot.site_id]))


class RecordMcap(gym.Wrapper):
    """Record every episode to ``path_pattern.format(episode=i)`` (one MCAP file per episode).

    Args:
        env: An ``Arm4DOF-v0`` environment (possibly wrapped).
        path_pattern: Output path; ``{episode}`` is replaced by the episode index (0, 1, ...).
            Without it only the latest episode is kept.
        policy: What drives the arm, for the metadata record (e.g. ``"ppo"``).
        **recorder_options: Keyword options of :class:`arm4dof.envs.logs.recorder.Recorder`.
    """

    def __init__(self, env: gym.Env, path_pattern: str | Path, *, policy: str = "policy",
                 **recorder_options: Any) -> None:
        super().__init__(env)
        self.path_pattern, self.policy = str(path_pattern), policy
        self._options, self._episode = recorder_options, -1
        self.recorder: Recorder | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Close the previous episode's file, start a new one and log the initial state."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._close_recorder()
        self._episode += 1
        base = self.env.unwrapped
        meta = run_metadata(base.model, controller=self.policy, seed=seed, episode=self._episode,
                            control_period_s=float(base.dt))
        self.recorder = Recorder(self.path_pattern.format(episode=self._episode), base.model, metadata=meta,
                                 controller=self.policy, **self._options)
        self.recorder.write_sample(base.data, sample_from_env(base, np.asarray(obs)))
        return obs, info

    def step(self, action: Any):
        """Step the env and log the new state."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.recorder is not None:
            self.recorder.write_sample(self.env.unwrapped.data, sample_from_env(self.env.unwrapped,
                                                                                np.asarray(obs)))
        return obs, reward, terminated, truncated, info

    def _close_recorder(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
            self.recorder = None

    def close(self) -> None:
        """Close the open MCAP file and the environment."""
        self._close_recorder()
        super().close()

"""One control period of the Gymnasium environments: the held action applied for ``frame_skip`` physics steps.

The single environment (:class:`~arm4dof.envs.gym.arm_env.Arm4DOFEnv`) and the batched one
(:mod:`~arm4dof.envs.gym.batched`) both step through :func:`control_period`, so their rollouts advance and
count energy and MuJoCo warnings the same way.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from arm4dof.envs.core import Rollout
from arm4dof.envs.core.metrics import add_energy

__all__ = ["control_period"]


def control_period(rollout: Rollout, frame_skip: int, active: NDArray | None = None) -> tuple[NDArray, NDArray]:
    """Control and advance ``rollout`` ``frame_skip`` times with its policy's held action.

    Returns:
        The electrical energy drawn in the period (:func:`~arm4dof.envs.core.metrics.add_energy`,
        eq 9) [J], ``(B,)``, and which MuJoCo warnings were raised in it, ``(B, mjNWARNING)`` bool,
        or None when none was.
    """
    h, limit = rollout.task.timestep_s, rollout.robot.current_limit_a
    energy = np.zeros(rollout.batch_size)
    for _ in range(frame_skip):
        u = rollout.control().result.voltage_v
        rollout.advance(active)
        add_energy(energy, h, u, rollout.observe()[0], limit)  # observed now, cached for the next control
    warned = rollout.warnings_raised(active)
    if active is not None:
        energy *= active
    return energy, warned

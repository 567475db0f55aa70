"""Gymnasium environments of arm4dof; importing this package registers ``Arm4DOF-v0``.

Both ``gymnasium.make("envs:Arm4DOF-v0")`` (Gymnasium imports this package) and
``import envs; gymnasium.make("Arm4DOF-v0")`` work. Entry points are strings, so
importing ``envs`` loads neither MuJoCo nor the environment modules.

``gymnasium.make_vec("Arm4DOF-v0", n)`` defaults to the batched environment
(``vectorization_mode="vector_entry_point"``, :mod:`envs.batched`);
``"sync"`` and ``"async"`` give Gymnasium's own vector environments.
"""

from __future__ import annotations

import gymnasium

from .gl_check import check_requested_backend

__all__ = ["ENV_ID"]

check_requested_backend()  # before anything imports mujoco, which reads MUJOCO_GL once

ENV_ID = "Arm4DOF-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID,
        entry_point="envs.arm_env:Arm4DOFEnv",
        vector_entry_point="envs.batched:BatchedArm4DOFEnv",
    )

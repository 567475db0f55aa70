"""Registration of the Gymnasium ids, run when ``arm4dof`` is imported.

``gymnasium.make("arm4dof:Arm4DOF-v1")`` imports ``arm4dof``, which calls
:func:`register_envs`; entry points are strings, so nothing heavier than Gymnasium
is imported until an environment is made. ``gymnasium.make_vec("arm4dof:Arm4DOF-v1", n)``
defaults to the batched environment (``vectorization_mode="vector_entry_point"``,
:mod:`arm4dof.envs.gym.batched`); ``"sync"`` and ``"async"`` give Gymnasium's own.

* ``Arm4DOF-v0``: 1 kHz, volts, self-truncating (kept for reproducibility; no ``max_episode_steps``).
* ``Arm4DOF-v1``: 100 Hz, [-1, 1] actions, ``max_episode_steps`` = :data:`V1_MAX_EPISODE_STEPS`.

``gymnasium.make`` adds no passive env checker to either (``disable_env_checker=True``):
Gymnasium's ``PassiveEnvChecker`` marks its first reset as checked before that reset returns, so
a first reset that raises (bad options, say) leaves it failing every later step with a
``TypeError``. The tests run Gymnasium's full ``gymnasium.utils.env_checker.check_env`` on both
instead; ``gymnasium.make(..., disable_env_checker=False)`` brings the passive checker back.
"""

from __future__ import annotations

import gymnasium

__all__ = ["ENV_ID", "ENV_ID_V1", "V1_MAX_EPISODE_STEPS", "register_envs"]

ENV_ID = "Arm4DOF-v0"
ENV_ID_V1 = "Arm4DOF-v1"
#: Steps of a v1 episode: 2 s at the default 100 Hz.
V1_MAX_EPISODE_STEPS = 200


def register_envs() -> None:
    """Register every id of this package once (a second call does nothing)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="arm4dof.envs.gym.arm_env:Arm4DOFEnv",
                           vector_entry_point="arm4dof.envs.gym.batched:BatchedArm4DOFEnv", disable_env_checker=True)
    if ENV_ID_V1 not in gymnasium.registry:
        gymnasium.register(id=ENV_ID_V1, entry_point="arm4dof.envs.gym.arm_env_v1:Arm4DOFEnvV1",
                           vector_entry_point="arm4dof.envs.gym.batched:BatchedArm4DOFEnvV1",
                           max_episode_steps=V1_MAX_EPISODE_STEPS, disable_env_checker=True)

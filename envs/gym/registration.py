"""Registration of the Gymnasium ids, run when ``arm4dof`` is imported.

``gymnasium.make("arm4dof:Arm4DOF-v0")`` imports ``arm4dof``, which calls
:func:`register_envs`; entry points are strings, so nothing heavier than Gymnasium
is imported until an environment is made. ``gymnasium.make_vec("arm4dof:Arm4DOF-v0", n)``
defaults to the batched environment (``vectorization_mode="vector_entry_point"``,
:mod:`arm4dof.envs.gym.batched`); ``"sync"`` and ``"async"`` give Gymnasium's own.

``gymnasium.make`` adds no passive env checker here (``disable_env_checker=True``): Gymnasium's
``PassiveEnvChecker`` marks its first reset as checked before that reset returns, so a first
reset that raises (bad options, say) leaves it failing every later step with a ``TypeError``.
The tests run Gymnasium's full ``gymnasium.utils.env_checker.check_env`` on the env instead;
``gymnasium.make(..., disable_env_checker=False)`` brings the passive checker back.
"""

from __future__ import annotations

import gymnasium

__all__ = ["ENV_ID", "register_envs"]

ENV_ID = "Arm4DOF-v0"


def register_envs() -> None:
    """Register every id of this package once (a second call does nothing)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="arm4dof.envs.gym.arm_env:Arm4DOFEnv",
                           vector_entry_point="arm4dof.envs.gym.batched:BatchedArm4DOFEnv", disable_env_checker=True)

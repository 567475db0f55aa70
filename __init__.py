"""arm4dof: redundancy resolution of a human-like reach (Lazarević 2005) on MuJoCo with DC motors.

The repository's folders install as one package::

    arm4dof.assets       the MJCF model and its loader
    arm4dof.controllers  State, the criteria of section 3, eq 53, the motor inversion
    arm4dof.envs         the simulation core, Gymnasium envs, MCAP logs, rendering and video
    arm4dof.experiments  the ``arm4dof`` command line, the paper run, campaigns

Importing the package registers the Gymnasium ids (``gymnasium.make("arm4dof:Arm4DOF-v0")``)
with string entry points, once Gymnasium is imported (at once if it already is): it loads neither
Gymnasium, MuJoCo nor the environment modules (:mod:`arm4dof.envs.gym.registration`). Where another import
hook claims Gymnasium's import first (a type-checking hook over every package, say), call
:func:`register_envs` once after importing Gymnasium.
"""

from __future__ import annotations

from .errors import Arm4dofError
from .envs.gym.registration import register_envs, register_when_gymnasium_loads
from .version import __version__

__all__ = ["Arm4dofError", "__version__", "register_envs"]

register_when_gymnasium_loads()

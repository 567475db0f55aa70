"""Registration of the Gymnasium ids, without importing Gymnasium when ``arm4dof`` is imported.

``import arm4dof`` calls :func:`register_when_gymnasium_loads`: if Gymnasium is already imported it
registers the ids at once (:func:`register_envs`), else it puts a one-shot finder first on
``sys.meta_path`` (:class:`_RegisterAfterImport`) that, when Gymnasium is next imported, registers the
ids as soon as Gymnasium's package has finished executing, before that ``import`` returns. So a
campaign or the command line, which never make an environment, do not pay for Gymnasium's import,
and every way of reaching the ids keeps working:

* ``import arm4dof; import gymnasium; gymnasium.make("Arm4DOF-v1")`` (the finder registers them);
* ``import gymnasium; import arm4dof`` (registered at once);
* ``gymnasium.make("arm4dof:Arm4DOF-v1")`` alone (Gymnasium imports ``arm4dof``, which registers).

The finder is asked only if no finder before it on ``sys.meta_path`` claims ``gymnasium``: an import hook
inserted ahead of it that finds Gymnasium itself (typeguard's, beartype's claw over every package) leaves the
ids unregistered, and :func:`register_envs` (``arm4dof.register_envs()``) must then be called once.

Gymnasium 1.x has no plugin entry point group that it loads on import (gym 0.2x's ``gym.envs``
plugins were dropped), hence the finder. Entry points are strings, so nothing heavier than
Gymnasium is imported until an environment is made. ``gymnasium.make_vec("arm4dof:Arm4DOF-v1", n)``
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

import importlib.abc
import sys
from typing import Any

__all__ = ["ENV_ID", "ENV_ID_V1", "V1_MAX_EPISODE_STEPS", "register_envs", "register_when_gymnasium_loads"]

ENV_ID = "Arm4DOF-v0"
ENV_ID_V1 = "Arm4DOF-v1"
#: Steps of a v1 episode: 2 s at the default 100 Hz.
V1_MAX_EPISODE_STEPS = 200


def register_envs() -> None:
    """Register every id of this package once (a second call does nothing); imports Gymnasium."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="arm4dof.envs.gym.arm_env:Arm4DOFEnv",
                           vector_entry_point="arm4dof.envs.gym.batched:BatchedArm4DOFEnv", disable_env_checker=True)
    if ENV_ID_V1 not in gymnasium.registry:
        gymnasium.register(id=ENV_ID_V1, entry_point="arm4dof.envs.gym.arm_env_v1:Arm4DOFEnvV1",
                           vector_entry_point="arm4dof.envs.gym.batched:BatchedArm4DOFEnvV1",
                           max_episode_steps=V1_MAX_EPISODE_STEPS, disable_env_checker=True)


def register_when_gymnasium_loads() -> None:
    """Register the ids now if Gymnasium is imported, else right after its import (idempotent)."""
    if getattr(sys.modules.get("gymnasium"), "registry", None) is not None:
        register_envs()
    elif not any(_ours(f) for f in sys.meta_path):
        sys.meta_path.insert(0, _RegisterAfterImport())


def _ours(finder: Any) -> bool:
    """Whether ``finder`` is a :class:`_RegisterAfterImport`, also of another copy of this module (the same
    file imported under a second name when a test runs from the repository root)."""
    return getattr(finder, "registers_arm4dof", False)


class _RegisterAfterImport(importlib.abc.MetaPathFinder):
    """Finds nothing itself: for ``gymnasium`` it takes the spec the other finders give and wraps its
    loader (:class:`_Loader`) so that :func:`register_envs` runs once the package has executed. It leaves
    ``sys.meta_path`` only then: a mere ``importlib.util.find_spec("gymnasium")`` (a check that it is
    installed) imports nothing and keeps it waiting for the real import."""

    registers_arm4dof = True

    def find_spec(self, name: str, path: Any, target: Any = None) -> Any:
        if name != "gymnasium":
            return None
        for finder in sys.meta_path:
            find = getattr(finder, "find_spec", None)
            spec = None if _ours(finder) or find is None else find(name, path, target)
            if spec is not None:
                break
        else:
            return None  # not installed: the import fails as it would without arm4dof
        if spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        spec.loader = _Loader(spec.loader)
        return spec


class _Loader(importlib.abc.Loader):
    """Gymnasium's own loader, then :func:`register_envs`; the module keeps the real loader, and any other
    attribute is the real loader's."""

    def __init__(self, loader: importlib.abc.Loader) -> None:
        self.loader = loader

    def __getattr__(self, name: str) -> Any:
        if "loader" not in self.__dict__:  # while the object is being built (copy, pickle)
            raise AttributeError(name)
        return getattr(self.__dict__["loader"], name)

    def create_module(self, spec: Any) -> Any:
        return self.loader.create_module(spec)

    def exec_module(self, module: Any) -> None:
        module.__loader__ = module.__spec__.loader = self.loader
        self.loader.exec_module(module)
        for finder in [f for f in sys.meta_path if _ours(f)]:
            sys.meta_path.remove(finder)
        register_envs()

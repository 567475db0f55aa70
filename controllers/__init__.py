"""Redundancy resolution by local optimisation (Lazarević 2005, section 3), batched.

Every criterion is a :class:`~arm4dof.controllers.base.Controller`: call it with a
:class:`~arm4dof.controllers.state.State` and a :class:`~arm4dof.controllers.reference.Reference`
(both with a leading batch axis) and it returns a
:class:`~arm4dof.controllers.base.ControlResult` with the motor voltages.

The call trusts its inputs; arrays from outside go through
:func:`~arm4dof.controllers.state.check_state` and :meth:`Reference.of` first, which raise
:class:`ControllerInputError` naming the bad field. ``controller.options()`` is the record
of every constructor option, such that ``make(robot=robot, **controller.options())``
rebuilds it.
"""

from __future__ import annotations

import inspect
from importlib import import_module
from typing import Any, Iterator

from .base import ControlResult, Controller
from .errors import ControllerInputError
from .feedback import FEEDBACK_GAINS
from .reference import Reference
from .robot import MotorConstants, Robot
from .state import BATCH_FIELDS, State, check_state

__all__ = ["CONTROLLERS", "ControlResult", "Controller", "ControllerInputError", "MotorConstants", "Reference",
           "Robot", "State", "BATCH_FIELDS", "check_state", "controller_class", "controller_options", "make",
           "keyword_parameters", "option_names",
           "FEEDBACK_GAINS", "without_feedback"]

#: Name -> "module:Class" of every criterion.
CONTROLLERS = {
    "geometric": "geometric:GeometricController",
    "extended_jacobian": "extended_jacobian:ExtendedJacobianController",
    "velocity": "velocity:VelocityController",
    "acceleration": "acceleration:AccelerationController",
    "energy": "energy:EnergyController",
    "energy_regularised": "energy:RegularisedEnergyController",
}


def controller_class(name: str) -> type[Controller]:
    """The class of a controller name, imported on first use.

    Raises:
        ControllerInputError: On an unknown name.
    """
    if not isinstance(name, str) or name not in CONTROLLERS:
        raise ControllerInputError(f"unknown controller {name!r}; choose from {sorted(CONTROLLERS)}")
    module, cls = CONTROLLERS[name].split(":")
    return getattr(import_module(f"{__name__}.{module}"), cls)


def make(name: str, robot: Robot, **options) -> Controller:
    """Build a controller by name.

    Args:
        name: One of :data:`CONTROLLERS`.
        robot: The arm.
        **options: Keyword options of that controller (e.g. a controller's ``options()``
            without ``"name"``).

    Raises:
        ControllerInputError: On an unknown name, a robot that is not a :class:`Robot`, an option the
            controller does not have (naming the controller and listing its options) or a bad option's value.
    """
    cls = controller_class(name)
    accepted = option_names(cls)
    unknown = sorted(set(options) - set(accepted))
    if unknown:
        raise ControllerInputError(f"controller {name!r} has no option {', '.join(map(repr, unknown))}; "
                                   f"its options are {', '.join(accepted)}")
    return cls(robot, **options)


def keyword_parameters(cls: type[Controller]) -> Iterator[inspect.Parameter]:
    """The keyword-only parameters of the constructors of a controller class and of its bases, the most derived
    class's first (an option a class passes on to its base appears once per constructor that declares it)."""
    for klass in cls.__mro__:
        if "__init__" in vars(klass) and issubclass(klass, Controller):
            yield from (p for p in inspect.signature(klass.__init__).parameters.values() if p.kind is p.KEYWORD_ONLY)


def option_names(cls: type[Controller]) -> list[str]:
    """The keyword options of a controller class: its constructor's and those it passes on to its bases'."""
    return list(dict.fromkeys(p.name for p in keyword_parameters(cls)))


def controller_options(name: str, weights: str | None = None) -> tuple[dict[str, Any], str]:
    """Keyword options for :func:`make` as ``arm4dof run`` builds a criterion, and the name of the weight
    actually used (``"model"`` by default for the synergy criteria).

    Raises:
        ControllerInputError: If ``weights`` is given for a criterion without synergy weights.
    """
    params = inspect.signature(controller_class(name)).parameters
    if "weights" in params:
        return {"weights": weights or "model"}, weights or "model"
    if weights is not None:
        raise ControllerInputError(f"controller {name!r} has no synergy weights; drop --weights")
    return {}, "synergy constraint" if name == "extended_jacobian" else "identity"


def without_feedback(controller: Controller) -> Controller:
    """The same criterion with every gain of :data:`FEEDBACK_GAINS` it has at 0 (open loop), else as
    ``controller.options()`` says."""
    options = controller.options()
    options.update({g: 0.0 for g in FEEDBACK_GAINS if g in options})
    return make(robot=controller.robot, **options)

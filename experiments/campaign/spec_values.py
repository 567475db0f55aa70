"""Validation of the values of a campaign spec: one checker per swept parameter.

Every checker takes the dotted key it reads (for the error message) and the raw
TOML value, and returns the value in :class:`~arm4dof.experiments.campaign.runspec.RunSpec`'s
form or raises :class:`SpecError` naming the key and what is allowed.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from functools import cache
from typing import Any

from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.controllers.base import Controller
from arm4dof.controllers.weights import WEIGHT_NAMES
from arm4dof.envs.core.task import run_length_problem, whole_steps
from arm4dof.errors import CampaignError, SpecError

from .spec_limits import INT64_MAX

__all__ = ["CampaignError", "SpecError", "CHECKERS", "CONTROLLER_NAMES", "VECTOR_LENGTHS", "gain_names", "accepts",
           "timestep_s"]

#: Names of the controllers a spec may sweep.
CONTROLLER_NAMES = tuple(controllers.CONTROLLERS)

#: Number of joints of the shipped arm (length of w).
N_JOINTS = 4


def _number(key: str, value: Any) -> float:
    """A finite TOML int or float (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SpecError(f"{key} must be a number, got {type(value).__name__} {value!r}")
    if not math.isfinite(value):
        raise SpecError(f"{key} must be finite, got {value!r}")
    return float(value)


def positive(key: str, value: Any) -> float:
    """A finite number > 0."""
    out = _number(key, value)
    if out <= 0:
        raise SpecError(f"{key} must be > 0, got {value!r}")
    return out


def non_negative(key: str, value: Any) -> float:
    """A finite number >= 0."""
    out = _number(key, value)
    if out < 0:
        raise SpecError(f"{key} must be >= 0, got {value!r}")
    return out


def seed(key: str, value: Any) -> int:
    """An integer in [0, 2^63 - 1] (the dataset stores seeds as int64)."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= INT64_MAX:
        raise SpecError(f"{key} must be an integer >= 0 and <= {INT64_MAX} (int64), got {value!r}")
    return value


@cache
def timestep_s() -> float:
    """The physics timestep h of the shipped arm, which every campaign run simulates [s]."""
    return float(load_model().opt.timestep)


def duration_of(h: float) -> Callable[[str, Any], float]:
    """A checker of a duration T [s] for a model whose physics step is ``h`` [s]: one step or more, at most
    ``MAX_STEPS`` of them (:func:`~arm4dof.envs.core.task.run_length_problem`) and a whole number of them, as
    ``arm4dof run`` requires (a run of another T ends at round(T / h) h, not at T). A random range's bounds
    (``.low``, ``.high``) are not run lengths: they need not be whole steps."""
    def check(key: str, value: Any) -> float:
        out = positive(key, value)
        problem = run_length_problem(key, out, h)  # the tasks' own rule, said before any run starts
        if problem is not None:
            raise SpecError(problem)
        steps = out / h
        if not key.endswith((".low", ".high")) and not whole_steps(out, h):
            raise SpecError(f"{key} = {value!r} s is not a whole number of physics steps of {h} s ({steps:.4f}): "
                            f"its runs would end at {round(steps) * h:g} s; give {round(steps) * h:g} s, say")
        return out
    return check


def duration(key: str, value: Any) -> float:
    """A duration T [s] on the shipped arm (:func:`duration_of` its :func:`timestep_s`)."""
    return duration_of(timestep_s())(key, value)


def vector(length: int) -> Callable[[str, Any], tuple[float, ...]]:
    """A checker for a list of ``length`` finite numbers."""
    def check(key: str, value: Any) -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) != length:
            raise SpecError(f"{key} must be a list of {length} numbers, got {value!r}")
        return tuple(_number(f"{key}[{i}]", v) for i, v in enumerate(value))
    return check


def choice(allowed: tuple[str, ...]) -> Callable[[str, Any], str]:
    """A checker for one of the strings ``allowed``."""
    def check(key: str, value: Any) -> str:
        if value not in allowed:
            raise SpecError(f"{key} must be one of {list(allowed)}, got {value!r}")
        return value
    return check


#: Parameter name -> checker of one value, in the order runs are expanded.
CHECKERS: dict[str, Callable[[str, Any], Any]] = {
    "controller": choice(CONTROLLER_NAMES),
    "weights": choice(WEIGHT_NAMES),
    "w": vector(N_JOINTS),
    "start_m": vector(3),
    "end_m": vector(3),
    "duration_s": duration,
    "motor_scale": positive,
    "noise_rad": non_negative,
    "seed": seed,
}

#: Parameters whose single value is a list: a list of lists is a sweep over them.
VECTOR_LENGTHS = {"w": N_JOINTS, "start_m": 3, "end_m": 3}


@cache
def gain_names(name: str) -> tuple[str, ...]:
    """Numeric keyword options (gains, damping, thresholds) of a controller and its base class."""
    names = []
    for fn in (controllers.controller_class(name).__init__, Controller.__init__):
        for p in inspect.signature(fn).parameters.values():
            if p.kind is p.KEYWORD_ONLY and isinstance(p.default, float) and p.name not in names:
                names.append(p.name)
    return tuple(sorted(names))


@cache
def accepts(name: str, option: str) -> bool:
    """Whether controller ``name`` takes the keyword option ``option`` (``weights`` or ``w``)."""
    return option in inspect.signature(controllers.controller_class(name)).parameters

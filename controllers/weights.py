"""Weighting matrices of the criteria: the synergy weight W = w w^T + S (eqs 48, 96-97).

S is diag a_ab(q0). ``"model"`` takes it from the model's own metric at q0
(the arm without the rotors' N^2 I, as the paper's S); ``"paper"`` uses eq 96 as
printed, whose a22 = 49/12 disagrees with the thin-rod model's 5/3 (NOTES.md).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ControllerInputError, check_finite, check_spd, check_weight
from .robot import Robot

__all__ = ["PAPER_S", "PAPER_W", "S_FLOOR", "WEIGHT_NAMES", "synergy_weight", "model_s", "synergy_matrix",
           "weight_vector"]

#: Smallest entry of the model's S [1], as a fraction of its largest: a link with almost no inertia about its
#: joint (a thin rod turning about its own axis: 1e-12 kg m^2 on arm7's last joint) would otherwise make W
#: nearly singular and that joint's motion free, so that the velocity and acceleration criteria saturate there.
#: The paper's arm (smallest/largest 1/8 by eq 96's rule) is unchanged by it.
S_FLOOR = 0.01

#: The S of eq 96 by name, as ``synergy_matrix(weights=...)``, ``--weights`` and campaign specs take it: the
#: model's diag M(q0) or the paper's printed one.
WEIGHT_NAMES = ("model", "paper")

#: Eq 96 as printed.
PAPER_S = np.diag([8 / 3, 49 / 12, 4 / 3, 1 / 3])
#: Eq 97 as printed: w w^T + PAPER_S with w = (1, 1, 1, 1).
PAPER_W = np.ones((4, 4)) + PAPER_S


def synergy_weight(s: ArrayLike, w: ArrayLike) -> NDArray:
    """W = w w^T + S (eq 48).

    Args:
        s: S, ``(n, n)``.
        w: Synergy weights w_a, ``(n,)``.

    Raises:
        ControllerInputError: If S or w is not finite, the shapes differ, or w is so large that
            W overflows.
    """
    s, w = check_finite("S", s), check_finite("w", w)
    if s.shape != (w.size, w.size):
        raise ControllerInputError(f"S must be ({w.size}, {w.size}) to match w, got {s.shape}")
    with np.errstate(over="ignore", invalid="ignore"):
        out = np.outer(w, w) + s
    if not np.isfinite(out).all():
        raise ControllerInputError(f"w = {w.tolist()} is too large: W = w w^T + S overflows to inf (eq 48)")
    return out


def model_s(robot: Robot, q0: ArrayLike | None = None) -> NDArray:
    """S = diag a_ab(q0) of the arm, rotor inertia excluded (eq 42), each entry at least :data:`S_FLOOR` times
    the largest; q0 defaults to ``qpos0``."""
    from .dynamics import Covariant

    q = robot.model.qpos0[robot.qpos_index] if q0 is None else check_finite("q0", q0)
    diag = np.diag(Covariant(robot).metric(q, with_rotors=False))
    return np.diag(np.maximum(diag, S_FLOOR * diag.max()))


def weight_vector(n: int, w: ArrayLike | None) -> NDArray:
    """The synergy or power weights w_a (eqs 42, 64) as a float ``(n,)`` array; default ones.

    Raises:
        ControllerInputError: If ``w`` is not finite, not of shape ``(n,)``, or so large that
            w w^T (eq 48; eq 64's power terms square as well) overflows.
    """
    if w is None:
        return np.ones(n)
    out = check_finite("w", w)
    if out.shape != (n,):
        raise ControllerInputError(f"w must have shape ({n},), got {out.shape}")
    with np.errstate(over="ignore"):
        square = np.outer(out, out)
    if not np.isfinite(square).all():
        raise ControllerInputError(f"w = {out.tolist()} is too large: w w^T overflows to inf")
    return out


def synergy_matrix(robot: Robot, *, weights: str | ArrayLike = "model", w: ArrayLike | None = None) -> NDArray:
    """The W a criterion uses, from a name or an explicit SPD matrix.

    Args:
        robot: The arm.
        weights: ``"model"``, ``"paper"`` (4-joint arms only) or an SPD ``(n, n)`` matrix.
        w: Synergy weights (default ones); ignored for an explicit matrix.

    Raises:
        ControllerInputError: On an unknown name, a matrix that is not SPD or a bad ``w``.
    """
    n = robot.nv
    w = weight_vector(n, w)
    if isinstance(weights, str):
        if weights == "model":
            out = synergy_weight(model_s(robot), w)
        elif weights == "paper":
            if n != 4:
                raise ControllerInputError(f"weights='paper' is eq 96 of the 4-DOF arm; this arm has {n} joints")
            out = synergy_weight(PAPER_S, w)
        else:
            raise ControllerInputError(f"unknown weights {weights!r}; use {', '.join(map(repr, WEIGHT_NAMES))} "
                                       "or an SPD matrix")
        check_spd("W", out, n)
        return out
    return check_weight("W", weights, n)

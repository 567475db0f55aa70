"""Weighted generalised pseudoinverse (eq 36) with singularity-robust damping.

    J_W^PI = W^-1 J^T (J W^-1 J^T)^-1                                    (eq 36)

computed from Cholesky factors and solves (never an explicit inverse), batched
over a leading axis. Near a singular J the inner matrix becomes
``J W^-1 J^T + lambda^2 I`` (damped least squares); the damping switches on only
when the smallest singular value sigma of the weighted Jacobian ``J L^-T``
(``W = L L^T``) falls below ``threshold``:

    lambda^2 = (1 - (sigma / threshold)^2) max_damping^2   if sigma < threshold, else 0
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .errors import check_finite, check_spd

__all__ = ["PinvResult", "WeightedPinv"]


@dataclass(frozen=True)
class PinvResult:
    """A batch of weighted pseudoinverse solutions.

    Attributes:
        x: The solution ``J_W^PI b``, shape ``(B, n)``.
        damping: lambda^2 used per batch member, shape ``(B,)``; 0 away from singularities.
        sigma_min: Smallest singular value of the weighted Jacobian, shape ``(B,)``.
        multiplier: The Lagrange multiplier lambda of eqs 34-35, shape ``(B, m)``.
    """

    x: NDArray[np.float64]
    damping: NDArray[np.float64]
    sigma_min: NDArray[np.float64]
    multiplier: NDArray[np.float64]


def _chol_solve(chol: NDArray, rhs: NDArray) -> NDArray:
    """Solve ``(L L^T) X = rhs`` with the lower Cholesky factor L, batched."""
    y = np.linalg.solve(chol, rhs)
    return np.linalg.solve(np.swapaxes(chol, -1, -2), y)


class WeightedPinv:
    """Weighted, damped pseudoinverse solver for ``J x = b`` minimising ``x^T W x``.

    Args:
        threshold: sigma below which damping starts [units of the weighted J].
        max_damping: lambda at sigma = 0 (so lambda^2 <= max_damping^2).

    Raises:
        ValueError: If an option is not finite and positive.
    """

    def __init__(self, *, threshold: float = 0.04, max_damping: float = 0.04) -> None:
        for name, value in (("threshold", threshold), ("max_damping", max_damping)):
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        self.threshold = float(threshold)
        self.max_damping = float(max_damping)

    def solve(
        self, jac: NDArray, weight: NDArray, rhs: NDArray, *, offset: NDArray | None = None
    ) -> PinvResult:
        """Minimise ``1/2 x^T W x + c^T x`` subject to ``J x = b`` (damped near singularities).

            x = W^-1 J^T (J W^-1 J^T + lambda^2 I)^-1 (b + J W^-1 c) - W^-1 c

        With ``c = 0`` this is ``J_W^PI b`` of eq 36.

        Args:
            jac: J, shape ``(B, m, n)``.
            weight: W, SPD, shape ``(B, n, n)`` or ``(n, n)``.
            rhs: b, shape ``(B, m)``.
            offset: Optional linear cost c, shape ``(B, n)``.

        Raises:
            ValueError: On non-finite input, mismatched shapes or a W that is not SPD.
        """
        jac, rhs = check_finite("J", jac), check_finite("b", rhs)
        if jac.ndim != 3 or rhs.shape != jac.shape[:2]:
            raise ValueError(f"J must be (B, m, n) and b (B, m); got {jac.shape} and {rhs.shape}")
        n = jac.shape[2]
        chol = check_spd("W", weight, n)
        chol = np.broadcast_to(chol, (jac.shape[0], n, n))
        # Weighted Jacobian Y = L^-1 J^T, so J W^-1 J^T = Y^T Y.
        y = np.linalg.solve(chol, np.swapaxes(jac, 1, 2))
        inner = np.swapaxes(y, 1, 2) @ y
        sigma = np.sqrt(np.clip(np.linalg.eigvalsh(inner)[:, 0], 0.0, None))
        ratio = np.clip(sigma / self.threshold, 0.0, 1.0)
        lam2 = (1.0 - ratio**2) * self.max_damping**2
        inner = inner + lam2[:, None, None] * np.eye(jac.shape[1])
        b = rhs
        winv_c = None
        if offset is not None:
            winv_c = _chol_solve(chol, check_finite("c", offset)[..., None])[..., 0]
            b = rhs + np.einsum("bmn,bn->bm", jac, winv_c)
        lam = _chol_solve(np.linalg.cholesky(inner), b[..., None])
        x = _chol_solve(chol, np.swapaxes(jac, 1, 2) @ lam)[..., 0]
        if winv_c is not None:
            x = x - winv_c
        return PinvResult(x=x, damping=lam2, sigma_min=sigma, multiplier=lam[..., 0])

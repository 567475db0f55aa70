"""Weighted generalised pseudoinverse (eq 36) with singularity-robust damping.

    J_W^PI = W^-1 J^T (J W^-1 J^T)^-1                                    (eq 36)

computed from Cholesky factors (:mod:`controllers.linalg`), batched over a leading
axis; a shared W is factored once, and one factorisation of J and W serves every
right-hand side (:meth:`WeightedPinv.prepare`). Near a singular J the inner matrix becomes
``J W^-1 J^T + lambda^2 I`` (damped least squares); the damping switches on only
when the smallest singular value sigma of the weighted Jacobian ``J L^-T``
(``W = L L^T``) falls below ``threshold`` (eigenvalues are computed only where the
bound ``sigma^2 >= 1 / tr((J W^-1 J^T)^-1)`` cannot rule that out):

    lambda^2 = (1 - (sigma / threshold)^2) max_damping^2   if sigma < threshold, else 0
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .errors import check_finite, check_spd
from .linalg import cho_inverse, cho_solve, cholesky, inverse_lower, matvec

__all__ = ["PinvResult", "PinvSystem", "WeightedPinv"]


@dataclass(frozen=True)
class PinvResult:
    """A batch of weighted pseudoinverse solutions.

    Attributes:
        x: The solution ``J_W^PI b``, shape ``(B, n)``.
        damping: lambda^2 used per batch member, shape ``(B,)``; 0 away from singularities.
        multiplier: The Lagrange multiplier lambda of eqs 34-35, shape ``(B, m)``.
        inner: ``J W^-1 J^T`` (undamped), shape ``(B, m, m)``, for :attr:`sigma_min`.
    """

    x: NDArray[np.float64]
    damping: NDArray[np.float64]
    multiplier: NDArray[np.float64]
    inner: NDArray[np.float64]

    @property
    def sigma_min(self) -> NDArray[np.float64]:
        """Smallest singular value of the weighted Jacobian, shape ``(B,)`` (computed on demand)."""
        return np.sqrt(np.clip(np.linalg.eigvalsh(self.inner)[:, 0], 0.0, None))


class PinvSystem:
    """J and W of one batch, factored once; :meth:`solve` any number of right-hand sides.

    Holds ``A = J W^-1``, the damping lambda^2, the Cholesky factor L of
    ``J W^-1 J^T + lambda^2 I`` and L^-1, which the near-singularity test needs anyway
    and which turns each solve into two batched products.

    Args:
        jac: J, ``(B, m, n)``.
        weight: ``("inverse", W^-1)`` for a shared ``(n, n)`` W or ``("chol", L)`` with
            ``W = L L^T`` batched ``(B, n, n)``.
        threshold, max_damping: As :class:`WeightedPinv`.
    """

    def __init__(self, jac: NDArray, weight: tuple[str, NDArray], threshold: float, max_damping: float) -> None:
        b, m, n = jac.shape
        self.jac, self.weight = jac, weight
        self.a = self.right_winv(jac)
        inner = self.a @ np.ascontiguousarray(np.swapaxes(jac, 1, 2))  # contiguous operands: fast matmul
        self.inner = 0.5 * (inner + np.swapaxes(inner, 1, 2))
        self.damping = np.zeros(b)
        with np.errstate(invalid="ignore", divide="ignore"):
            chol = cholesky(self.inner)
            # sigma^2 >= 1 / tr(inner^-1) = 1 / |L^-1|_F^2: rows past the threshold need no eigenvalues.
            linv = inverse_lower(chol)
            near = ~(np.einsum("bij,bij->b", linv, linv) * threshold**2 < 1.0)
        if near.any():
            sigma = np.sqrt(np.clip(np.linalg.eigvalsh(self.inner[near])[:, 0], 0.0, None))
            ratio = np.clip(sigma / threshold, 0.0, 1.0)
            self.damping[near] = (1.0 - ratio**2) * max_damping**2
            chol[near] = cholesky(self.inner[near] + self.damping[near, None, None] * np.eye(m))
            linv[near] = inverse_lower(chol[near])
        self.chol, self.chol_inv = chol, linv  # solves multiply by L^-1 and L^-T: two batched products

    def right_winv(self, mat: NDArray) -> NDArray:
        """``mat W^-1`` for stacked rows ``mat`` ``(B, k, n)`` (W symmetric): ``A = J W^-1`` for ``mat = J``."""
        kind, w = self.weight
        b, k, n = mat.shape
        if kind == "inverse":
            return (mat.reshape(-1, n) @ w).reshape(b, k, n)
        return np.swapaxes(cho_solve(w, np.swapaxes(mat, 1, 2)), 1, 2)

    def multiplier(self, rhs: NDArray) -> NDArray:
        """``lambda = (J W^-1 J^T + lambda^2 I)^-1 b = L^-T L^-1 b``, ``(B, m)``, unchecked: the
        multiplier of :meth:`solve` (whose ``x = A^T lambda``) for a trusted ``b``."""
        return np.einsum("bkm,bk->bm", self.chol_inv, matvec(self.chol_inv, rhs))

    def _winv(self, v: NDArray) -> NDArray:
        """W^-1 v, ``(B, n)``."""
        kind, mat = self.weight
        return v @ mat if kind == "inverse" else cho_solve(mat, v[..., None])[..., 0]

    def solve(self, rhs: NDArray, *, offset: NDArray | None = None) -> PinvResult:
        """Minimise ``1/2 x^T W x + c^T x`` subject to ``J x = b`` for this J and W.

            x = W^-1 J^T (J W^-1 J^T + lambda^2 I)^-1 (b + J W^-1 c) - W^-1 c
        """
        b = check_finite("b", rhs)
        if b.shape != self.jac.shape[:2]:
            raise ValueError(f"b must be {self.jac.shape[:2]}, got {b.shape}")
        winv_c = None
        if offset is not None:
            winv_c = self._winv(check_finite("c", offset))
            b = b + matvec(self.jac, winv_c)
        lam = self.multiplier(b)  # L^-T L^-1 b
        x = np.einsum("bmn,bm->bn", self.a, lam)
        if winv_c is not None:
            x = x - winv_c
        return PinvResult(x=x, damping=self.damping, multiplier=lam, inner=self.inner)


class WeightedPinv:
    """Weighted, damped pseudoinverse solver for ``J x = b`` minimising ``x^T W x``.

    A shared ``(n, n)`` W is checked and factored once and reused on later calls.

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
        self._winv: dict[bytes, NDArray] = {}

    def _factor(self, weight: NDArray, n: int) -> tuple[str, NDArray]:
        """Check W is SPD; W^-1 (cached) for a shared ``(n, n)`` W, else its Cholesky factor."""
        w = np.asarray(weight, dtype=float)
        key = w.tobytes() if w.shape == (n, n) else None
        if key is not None and key in self._winv:
            return "inverse", self._winv[key]
        chol = check_spd("W", w, n)
        if key is None:
            return "chol", chol
        if len(self._winv) > 16:
            self._winv.clear()
        self._winv[key] = cho_inverse(chol[None])[0]
        return "inverse", self._winv[key]

    def prepare(self, jac: NDArray, weight: NDArray) -> PinvSystem:
        """Factor J and W once for several :meth:`PinvSystem.solve` calls.

        Args:
            jac: J, shape ``(B, m, n)``.
            weight: W, SPD, shape ``(B, n, n)`` or ``(n, n)``.

        Raises:
            ValueError: On non-finite input, mismatched shapes or a W that is not SPD.
        """
        jac = check_finite("J", jac)
        if jac.ndim != 3:
            raise ValueError(f"J must be (B, m, n); got {jac.shape}")
        return PinvSystem(jac, self._factor(weight, jac.shape[2]), self.threshold, self.max_damping)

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
        return self.prepare(jac, weight).solve(rhs, offset=offset)

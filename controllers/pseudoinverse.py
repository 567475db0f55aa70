"""Weighted generalised pseudoinverse (eq 36) with singularity-robust damping.

    J_W^PI = W^-1 J^T (J W^-1 J^T)^-1                                    (eq 36)

computed with the batched kernels of :mod:`arm4dof.controllers.linalg` (W by Cholesky, the
inner 3x3 ``J W^-1 J^T`` of a 3-D task in closed form), batched over a leading axis; a
shared W is factored once, and one factorisation of J and W serves every right-hand
side (:meth:`WeightedPinv.prepare`). Near a singular J the inner matrix becomes
``J W^-1 J^T + lambda^2 I`` (damped least squares); the damping switches on only
when the smallest singular value sigma of the weighted Jacobian ``J L^-T``
(``W = L L^T``) falls below ``threshold`` (the least eigenvalue of ``J W^-1 J^T`` is found, by
Jacobi rotations, only where the bound ``sigma^2 >= 1 / tr((J W^-1 J^T)^-1)`` cannot rule that out,
or where ``det <= 1e-10 tr^m`` says the inverse whose trace it takes is not to be trusted):

    lambda^2 = (1 - (sigma / threshold)^2) max_damping^2   if sigma < threshold, else 0
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .compiled import kernels
from .errors import ControllerInputError, check_gain
from .linalg import cho_inverse, cho_solve, cholesky, gram3_inverse, inverse_lower, outside_unit, right_mul, sym3_inverse

_pinv = kernels("controllers._pinv")  # controllers/_pinv.pyx, compiled at install

__all__ = ["PinvResult", "PinvSystem", "WeightedPinv"]


@dataclass(slots=True)  # built every step: a slotted record, read-only by convention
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

    Holds ``A = J W^-1``, the damping lambda^2 and a factor of ``(J W^-1 J^T + lambda^2 I)^-1``
    (its closed-form inverse for a 3-D task, else L^-1 of its Cholesky factor), whose trace
    the near-singularity test needs anyway and which turns each solve into two or three
    batched products.

    Args:
        jac: J, ``(B, m, n)``.
        weight: ``("inverse", W^-1)`` for a shared ``(n, n)`` W or ``("chol", L)`` with
            ``W = L L^T`` batched ``(B, n, n)``.
        threshold, max_damping: As :class:`WeightedPinv`.
    """

    def __init__(self, jac: NDArray, weight: tuple[str, NDArray], threshold: float, max_damping: float) -> None:
        jac = np.ascontiguousarray(jac, dtype=float)  # the compiled kernels read C-ordered float64
        b, m, n = jac.shape
        self.jac, self.weight = jac, weight
        if m == 3 and weight[0] == "inverse":  # a 3-D task with a shared W: every step below in one compiled pass
            self.a, self.inner, inverse, self.damping = _pinv.prepare3(jac, weight[1], threshold, max_damping)
            self.factor = ("inverse", inverse)
            return
        self.a = self.right_winv(jac)
        self.damping = np.zeros(b)
        # sigma^2 >= 1 / tr(inner^-1): rows past the threshold need no eigenvalues. A rounded
        # singular inner can come out indefinite, with a trace <= 0 (or NaN): near as well.
        if m == 3:  # a 3-D task: the inner matrix, its inverse and the test in one compiled pass
            self.inner, inverse, _, near = gram3_inverse(self.a, jac, threshold**2)
            factor = ("inverse", inverse)
        else:
            # Only the lower triangle is read (factor, eigvalsh): no symmetrisation needed.
            self.inner = self.a @ np.ascontiguousarray(np.swapaxes(jac, 1, 2))  # contiguous operands: fast matmul
            factor = self._inner_factor(self.inner)
            with np.errstate(invalid="ignore", over="ignore"):  # a NaN state: near, as in the kernels
                scale = np.einsum("bii->b", self.inner) ** m
                near = outside_unit(self._trace_inverse(factor), threshold**2) | ~(np.linalg.det(self.inner) > 1e-10 * scale)
        if near.any():
            self.damping[near] = _pinv.damping_of(np.ascontiguousarray(self.inner[near]), threshold, max_damping)
            factor[1][near] = self._inner_factor(self.inner[near] + self.damping[near, None, None] * np.eye(m))[1]
        self.factor = factor

    @staticmethod
    def _inner_factor(inner: NDArray) -> tuple[str, NDArray]:
        """``("inverse", inner^-1)`` for a 3-D task (closed form), else ``("lower_inverse", L^-1)``
        with ``inner = L L^T``: the factored form keeps the residual small for the larger, less
        well-conditioned systems (the energy criterion's kink adds a fourth row)."""
        if inner.shape[1:] == (3, 3):
            return "inverse", sym3_inverse(inner)
        with np.errstate(invalid="ignore", divide="ignore"):
            return "lower_inverse", inverse_lower(cholesky(inner))

    @staticmethod
    def _trace_inverse(factor: tuple[str, NDArray]) -> NDArray:
        """``tr(inner^-1)``, ``(B,)``: the trace of the inverse, or ``|L^-1|_F^2``."""
        kind, mat = factor
        return np.einsum("bii->b", mat) if kind == "inverse" else np.einsum("bij,bij->b", mat, mat)

    def right_winv(self, mat: NDArray) -> NDArray:
        """``mat W^-1`` for stacked rows ``mat`` ``(B, k, n)`` (W symmetric): ``A = J W^-1`` for ``mat = J``."""
        kind, w = self.weight
        if kind == "inverse":
            return right_mul(mat, w)
        # C order, as from right_mul: the compiled kernels that read A take C-ordered arrays only.
        return np.ascontiguousarray(np.swapaxes(cho_solve(w, np.swapaxes(mat, 1, 2)), 1, 2))

    def _winv(self, v: NDArray) -> NDArray:
        """W^-1 v, ``(B, n)``."""
        kind, mat = self.weight
        return right_mul(v, mat) if kind == "inverse" else cho_solve(mat, v[..., None])[..., 0]

    def solve(self, rhs: NDArray, *, offset: NDArray | None = None) -> PinvResult:
        """Minimise ``1/2 x^T W x + c^T x`` subject to ``J x = b`` for this J and W.

            x = W^-1 J^T (J W^-1 J^T + lambda^2 I)^-1 (b + J W^-1 c) - W^-1 c

        Args:
            rhs: b, ``(B, m)`` float.
            offset: Optional linear cost c, ``(B, n)`` float.
        """
        winv_c = _NO_OFFSET if offset is None else np.ascontiguousarray(self._winv(offset))
        kind, mat = self.factor
        x, lam = _pinv.solve(self.a, self.jac, mat, kind == "lower_inverse", np.ascontiguousarray(rhs, dtype=float),
                             winv_c)
        return PinvResult(x=x, damping=self.damping, multiplier=lam, inner=self.inner)


#: ``winv_c`` of ``_pinv.solve`` without a linear cost: no rows.
_NO_OFFSET = np.empty((0, 0))


class WeightedPinv:
    """Weighted, damped pseudoinverse solver for ``J x = b`` minimising ``x^T W x``.

    A shared ``(n, n)`` W is factored once and reused on later calls. The arrays are
    trusted: J ``(B, m, n)``, b ``(B, m)``, c ``(B, n)`` finite floats and W symmetric
    (callers check a user's W with :func:`~arm4dof.controllers.errors.check_spd`).

    Args:
        threshold: sigma below which damping starts [units of the weighted J].
        max_damping: lambda at sigma = 0 (so lambda^2 <= max_damping^2).

    Raises:
        ControllerInputError: If an option is not finite and positive.
    """

    def __init__(self, *, threshold: float = 0.04, max_damping: float = 0.04) -> None:
        self.threshold = check_gain("threshold", threshold, positive=True)
        self.max_damping = check_gain("max_damping", max_damping, positive=True)
        self._winv: dict[bytes, NDArray] = {}

    def _factor(self, weight: NDArray) -> tuple[str, NDArray]:
        """W^-1 (cached) for a shared ``(n, n)`` W, else the Cholesky factor of the batched W."""
        w = np.asarray(weight, dtype=float)
        if w.ndim == 3:
            return "chol", _cholesky(w)
        return "inverse", self.inverse_of(w)

    def inverse_of(self, weight: NDArray) -> NDArray:
        """W^-1 of a shared SPD ``(n, n)`` W, C-ordered float64, cached by W's bytes (a criterion's fixed W is
        inverted once); the same object is returned for the same W.

        Raises:
            ControllerInputError: If W is not positive definite.
        """
        key = weight.tobytes()
        found = self._winv.get(key)
        if found is None:
            if len(self._winv) > 16:
                self._winv.clear()
            found = self._winv[key] = np.ascontiguousarray(cho_inverse(_cholesky(np.asarray(weight, dtype=float))[None])[0])
        return found

    def prepare(self, jac: NDArray, weight: NDArray) -> PinvSystem:
        """Factor J and W once for several :meth:`PinvSystem.solve` calls.

        Args:
            jac: J, shape ``(B, m, n)``.
            weight: W, SPD, shape ``(B, n, n)`` or ``(n, n)``.

        Raises:
            ControllerInputError: If W is not positive definite.
        """
        return PinvSystem(jac, self._factor(weight), self.threshold, self.max_damping)

    def solve(self, jac: NDArray, weight: NDArray, rhs: NDArray, *, offset: NDArray | None = None) -> PinvResult:
        """Minimise ``1/2 x^T W x + c^T x`` subject to ``J x = b`` (damped near singularities).

            x = W^-1 J^T (J W^-1 J^T + lambda^2 I)^-1 (b + J W^-1 c) - W^-1 c

        With ``c = 0`` this is ``J_W^PI b`` of eq 36.

        Args:
            jac: J, shape ``(B, m, n)``.
            weight: W, SPD, shape ``(B, n, n)`` or ``(n, n)``.
            rhs: b, shape ``(B, m)``.
            offset: Optional linear cost c, shape ``(B, n)``.

        Raises:
            ControllerInputError: If W is not positive definite.
        """
        return self.prepare(jac, weight).solve(rhs, offset=offset)


def _cholesky(w: NDArray) -> NDArray:
    """Lower Cholesky factor of W (LAPACK), ``ControllerInputError`` if it is not positive definite."""
    try:
        return np.linalg.cholesky(w)
    except np.linalg.LinAlgError as exc:
        raise ControllerInputError("W must be positive definite") from exc

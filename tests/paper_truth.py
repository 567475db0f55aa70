"""Independent truth for the criteria tests, typed in from the paper and computed with numpy only.

Source: M. Lazarević, "Optimal Control of Redundant Robots in Human-Like Fashion",
FME Transactions 33 (2005), section 4. Nothing here imports arm4dof: the tests compare the
project against these functions.

- Eq 89 is typed in as a sum of trigonometric monomials, so J (eq 92), its time derivative and
  the second-order term A(q, qd) of eq 56 are exact derivatives of the printed direct kinematics.
- Eqs 93-95 are typed in as printed, to show their misprints.
- Eqs 90-91 are the reach and its timing law, differentiated by hand.
- Eqs 96-97 are typed in as printed; S is also built from the thin-rod formula m L^2 / 3 plus
  the parallel-axis distances of Table 1, at q = 0.
- J_W^PI = W^-1 J^T (J W^-1 J^T)^-1 (eq 36) with numpy's solve, and a plain RK4.
"""

from __future__ import annotations

import numpy as np

# Eq 89, one string per coordinate: each term is a sign and factors s<k> = sin q^k, c<k> = cos q^k.
EQ89 = (
    "-s1 +s1s3 +c1c3s2 +c1c4c2 +s4c1s2s3 -s4s1c3",  # x_H
    "+c1 -c1s3 +s1s2c3 +s1c2c4 +s4c1c3 +s4s1s2s3",  # y_H
    "+c2c3 +c2s4s3 -s2c4",                          # z_H
)


def _monomials() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq 89 as arrays over its terms: coordinate ``(T,)``, sign ``(T,)`` and phase ``(T, 4)``.
    A term is sign * prod_k cos(q_k + phase_k), as sin q = cos(q - pi/2); a joint absent from
    a term has phase NaN (factor 1)."""
    coord, sign, phase = [], [], []
    for i, row in enumerate(EQ89):
        for term in row.split():
            p = np.full(4, np.nan)
            for kind, k in zip(term[1::2], term[2::2]):
                p[int(k) - 1] = -np.pi / 2 if kind == "s" else 0.0
            coord.append(i)
            sign.append(1.0 if term[0] == "+" else -1.0)
            phase.append(p)
    return np.array(coord), np.array(sign), np.array(phase)


_COORD, _SIGN, _PHASE = _monomials()
_ONE_HOT = np.eye(3)[_COORD]  # (T, 3): sums the terms of each coordinate


def _derivatives(q: np.ndarray, orders: np.ndarray) -> np.ndarray:
    """Partial derivatives of eq 89 at q, exactly, ``(K, 3)`` for ``orders`` ``(K, 4)`` (how often
    to differentiate in each q_k). Each derivative of cos(q + phase) shifts the phase by +pi/2;
    a joint absent from a term makes any derivative in it zero."""
    present = ~np.isnan(_PHASE)  # (T, 4)
    shifted = np.cos(q + np.nan_to_num(_PHASE)[None] + orders[:, None, :] * np.pi / 2)  # (K, T, 4)
    absent = np.where(orders[:, None, :] > 0, 0.0, 1.0)
    factors = np.where(present[None], shifted, absent)
    return (np.prod(factors, axis=-1) * _SIGN) @ _ONE_HOT


_EYE = np.eye(4, dtype=int)
_PAIRS = (_EYE[:, None, :] + _EYE[None, :, :]).reshape(16, 4)


def tip(q: np.ndarray) -> np.ndarray:
    """(x_H, y_H, z_H) of eq 89 [m]."""
    return _derivatives(np.asarray(q, float), np.zeros((1, 4), int))[0]


def jacobian(q: np.ndarray) -> np.ndarray:
    """J = d x_H / d q of eq 89 (eq 92), ``(3, 4)`` [m/rad]."""
    return _derivatives(np.asarray(q, float), _EYE).T


def hessian(q: np.ndarray) -> np.ndarray:
    """d^2 x_H / dq_a dq_b of eq 89, ``(3, 4, 4)``."""
    return _derivatives(np.asarray(q, float), _PAIRS).T.reshape(3, 4, 4)


def jacobian_dot(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """dJ/dt = sum_c d J / dq_c qd_c along a motion with velocity qd, ``(3, 4)``."""
    return np.einsum("iab,b->ia", hessian(q), qd)


def printed_jacobian(q: np.ndarray) -> np.ndarray:
    """J as printed in eqs 93-95, misprints and all."""
    s1, s2, s3, s4 = np.sin(q)
    c1, c2, c3, c4 = np.cos(q)
    j11 = c1 * (s3 - 1) - s1 * s2 * c3 - s1 * c1 * c2 - s1 * s2 * s3 * s4 - s4 * c1 * c3
    j12 = c1 * c2 * c3 - c1 * c4 * s2 + s4 * c1 * c2 * s3
    j13 = s1 * c3 - c1 * s3 * s2 + s1 * s4 * s3 + s2 * s4 * c3 * c1
    j14 = -c1 * c2 * s4 - s1 * c3 * c4
    j21 = s1 * (s3 - 1) - s1 * s4 * c3 + c1 * (s2 * c3 + c2 * c4 + s2 * s3 * s4)
    j22 = s1 * (c2 * c3 - s2 * c4 + c2 * s3)
    j23 = c1 * (c3 - s3 * s4) + s1 * s2 * (c3 - s3)
    j24 = -s1 * c2 * s4 + c4 * c1 * c3 + c4 * s1 * s2 * s3
    j32 = -s2 * (c3 + s4 * s3) - c2 * c4
    j33 = c2 * (s4 * c3 - s3)
    j34 = c2 * s3 * c4 + s2 * s4
    return np.array([[j11, j12, j13, j14], [j21, j22, j23, j24], [0.0, j32, j33, j34]])


#: Eq 90's start and end points [m].
X0_M, XK_M = np.array([1.0, 1.0, 1.0]), np.array([1.2, 0.6, 1.1])


def reach(t_s: float, duration_s: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x_H(t), its velocity and acceleration (eqs 90-91) for 0 <= t <= T: [m], [m/s], [m/s^2]."""
    T, t = duration_s, t_s
    alpha = 6 * t**2 / T**2 - 8 * t**3 / T**3 + 3 * t**4 / T**4
    alpha_d = 12 * t / T**2 - 24 * t**2 / T**3 + 12 * t**3 / T**4
    alpha_dd = 12 / T**2 - 48 * t / T**3 + 36 * t**2 / T**4
    beta = t / T * (1 - t / T) ** 2
    beta_d = (1 - t / T) ** 2 / T - 2 * t / T**2 * (1 - t / T)
    beta_dd = -4 / T**2 * (1 - t / T) + 2 * t / T**3
    d, b = XK_M - X0_M, np.array([0.0, 2.0, -1.0])  # eq 90: + 2 beta on y, - beta on z
    return X0_M + alpha * d + beta * b, alpha_d * d + beta_d * b, alpha_dd * d + beta_dd * b


#: Eq 96 and eq 97 as printed [kg m^2].
S_EQ96 = np.diag([8 / 3, 49 / 12, 4 / 3, 1 / 3])
W_EQ97 = np.array([[11 / 3, 1, 1, 1], [1, 61 / 12, 1, 1], [1, 1, 7 / 3, 1], [1, 1, 1, 4 / 3]])


def thin_rod_s(mass_kg: float = 1.0) -> np.ndarray:
    """S = diag a_aa(q = 0) of three uniform thin rods of 1 m (Table 1), ``(4, 4)`` [kg m^2].

    a_aa is the moment of inertia, about joint a's axis, of the rods joint a moves. At q = 0 the
    rods run along y, z and x from the origin through (0,1,0), (0,1,1) to (1,1,1). A rod at
    perpendicular distance d(s) from the axis, s in [0, 1], contributes m int_0^1 d(s)^2 ds; the
    integrand is a quadratic in s, so Simpson's rule is exact. A thin rod has no axial inertia.
    """
    rods = [(np.zeros(3), np.array([0.0, 1, 0])), (np.array([0.0, 1, 0]), np.array([0.0, 1, 1])),
            (np.array([0.0, 1, 1]), np.array([1.0, 1, 1]))]
    # (point on the axis, direction); joints 1, 2 move all three rods, joint 3 rods 2-3, joint 4 rod 3.
    axes = [(np.zeros(3), np.array([0.0, 0, 1]), 0), (np.zeros(3), np.array([0.0, 1, 0]), 0),
            (np.array([0.0, 1, 0]), np.array([1.0, 0, 0]), 1), (np.array([0.0, 1, 1]), np.array([0.0, 0, 1]), 2)]

    def d2(p: np.ndarray, o: np.ndarray, e: np.ndarray) -> float:
        r = p - o
        return float(r @ r - (r @ e) ** 2)

    s = []
    for origin, axis, first in axes:
        total = 0.0
        for a, b in rods[first:]:
            total += mass_kg * (d2(a, origin, axis) + 4 * d2((a + b) / 2, origin, axis) + d2(b, origin, axis)) / 6
        s.append(total)
    return np.diag(s)


def synergy_w(s: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """W = w w^T + S (eqs 42, 48) with the example's w = (1, 1, 1, 1)."""
    w = np.ones(4) if w is None else w
    return np.outer(w, w) + s


def pinv_w(jac: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """J_W^PI = W^-1 J^T (J W^-1 J^T)^-1 (eqs 36, 50), ``(4, 3)``."""
    winv_jt = np.linalg.solve(weight, jac.T)
    return winv_jt @ np.linalg.inv(jac @ winv_jt)


def rk4(f, y0: np.ndarray, t_end_s: float, steps: int) -> np.ndarray:
    """y(t_end) of y' = f(t, y), y(0) = y0, by ``steps`` classical RK4 steps."""
    y, h = np.array(y0, float), t_end_s / steps
    for k in range(steps):
        t = k * h
        k1 = f(t, y)
        k2 = f(t + h / 2, y + h / 2 * k1)
        k3 = f(t + h / 2, y + h / 2 * k2)
        k4 = f(t + h, y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y


def velocity_q_final(weight: np.ndarray, steps: int = 400, duration_s: float = 1.0) -> np.ndarray:
    """q(T) of qd = J_W^PI(q) xd(t) (eq 50) from q = 0, by RK4 [rad]."""
    return rk4(lambda t, q: pinv_w(jacobian(q), weight) @ reach(t, duration_s)[1], np.zeros(4), duration_s, steps)


def acceleration_rhs(q: np.ndarray, qd: np.ndarray, xdd: np.ndarray, weight: np.ndarray,
                     null_damping: float) -> np.ndarray:
    """qdd of eq 63, J_W^PI (xdd - A(q, qd)) with A = Jdot qd (eq 56), minus k_n (I - J_W^PI J) qd."""
    jac = jacobian(q)
    pinv = pinv_w(jac, weight)
    return pinv @ (xdd - jacobian_dot(q, qd) @ qd) - null_damping * (np.eye(4) - pinv @ jac) @ qd


def acceleration_q_final(weight: np.ndarray, null_damping: float, steps: int = 400,
                         duration_s: float = 1.0) -> np.ndarray:
    """q(T) of eq 63 (plus null-space damping k_n [1/s]) from q = 0, qd = J_W^PI xd(0), by RK4 [rad]."""
    def f(t: float, y: np.ndarray) -> np.ndarray:
        return np.concatenate([y[4:], acceleration_rhs(y[:4], y[4:], reach(t, duration_s)[2], weight, null_damping)])

    qd0 = pinv_w(jacobian(np.zeros(4)), weight) @ reach(0.0, duration_s)[1]
    return rk4(f, np.concatenate([np.zeros(4), qd0]), duration_s, steps)[:4]

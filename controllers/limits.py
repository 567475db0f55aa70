"""Joint limits: a null-space barrier every criterion adds to its cost, and a last-resort clamp.

Where a model limits a joint (``range`` on a limited joint, ``jnt_limited``), with centre
c = (lo + hi) / 2 and half-range r = (hi - lo) / 2, its normalised distance to the nearest limit is

    d(q) = 1 - |q - c| / r        (1 at the centre, 0 at a limit, < 0 past it)

and the limit potential, over the limited joints j, with the activation distance d0 (``limit_margin``),

    P(q) = sum_j phi(d_j),   phi(d) = d / d0 - 1 - ln(d / d0)  for 0 < d < d0,  0 for d >= d0

is zero (and flat: phi(d0) = phi'(d0) = 0) in the middle of the range and grows without bound
towards a limit (a logarithmic barrier). Its gradient, the one each criterion uses,

    dP/dq_j = sgn(q_j - c_j) (1 / d_j - 1 / d0) / r_j      (d_j taken >= D_MIN, so it stays finite)

grows like 1/d: a barrier whose push at D_MIN is 1/D_MIN = 100 times 1/r, not the 1/d^2 of an
inverse barrier, so that a joint that starts near a limit is pushed away without a torque spike.

enters a criterion as the linear cost c = g diag(W) dP/dq of its weighted pseudoinverse solve
(``PinvSystem.solve(b, offset=c)``: min 1/2 x^T W x + c^T x s.t. J x = b), g being ``limit_gain``.
The solution changes by -(I - J_W^PI J) W^-1 diag(W) g dP/dq; for a diagonal W that is
-(I - J_W^PI J) g dP/dq, the push g dP/dq projected onto the task's null space, in the units of the
criterion's joint variable whatever W holds (a reflected rotor inertia of 1 kg m^2 scales nothing).
The diagonal, not W itself, keeps the push on the joints that are near a limit when W is full (eq 48's
w w^T; the energy criterion's W M): W^-1 W would be exact there but W's off-diagonal terms, taken
through M^-1 and the null-space projection, turn it against the barrier on the Panda (measured:
energy_regularised then left q6's range at every gain tried, 3-100 1/s^2). For a single joint near a
limit and a diagonal W the change lowers P (the diagonal entry of I - J_W^PI J is in [0, 1]), and it
never moves the tip. P has no unit and dP/dq is in 1/rad, so g is in 1/s for a joint velocity (geometric,
velocity, extended_jacobian: :data:`VELOCITY_LIMIT_GAIN_PER_S`) and in 1/s^2 for a joint acceleration
(acceleration, energy, energy_regularised: :data:`ACCELERATION_LIMIT_GAIN_PER_S2`), rad being 1.
Without a limited joint there is no cost at all (``None``), so an unlimited arm runs bit for bit as before.

The clamp (:func:`clamp_acceleration`) is the last resort: the realised joint acceleration is
clipped so that the next velocity towards a limit, at the distance d left to it, is at most

    v_max(d) = min(d / tau, max(sqrt(2 a_max d), v - 2 a_max h))   (d >= 0, v the speed towards it;
                                                                 past a limit, d < 0: d / tau)

with tau the braking time (:data:`BRAKE_S`) and a_max the deceleration the joint's drive can give,

    a_max = s N K i_max / M_jj      (M_jj: the joint's diagonal inertia, armature included)

s being :data:`DECEL_SHARE`. The first bound makes the next semi-implicit Euler step,
q+ = q + h (qd + h qdd), stay inside [lo, hi] (tau >= h) and approach a limit no faster than
exponentially; the second starts the braking while the joint can still stop with a torque its motor
can give (v^2 = 2 a d is the distance a constant deceleration a needs), which d / tau alone does not
(a joint arriving fast asks for |qd| / h at once). A joint already faster than sqrt(2 a_max d) (a
start near a limit, or a drive that lagged) is slowed at 2 a_max rather than stopped in one step, as
long as d / tau allows. Braking along v_max asks for a_max until the two bounds meet
(d = 2 a_max tau^2), and for v / tau = 2 a_max at most after that. s trades the two ways a joint
leaves its range: a small s brakes early but long, and the clamp's steady demand (the criterion keeps
pulling) saturates a weak arm's drives (the paper's arm with human ranges under eq 64 left a range
at s <= 0.7); a large s brakes late, harder than a drive the criterion already saturates can follow
(the Panda under eq 64 left q7's range at s = 1). :data:`DECEL_SHARE` = 0.85 holds both; it is a measured
compromise, not a bound derived for every arm (README, "Joint limits"). It is not a guarantee: a drive saturated
by the criterion's own command (voltage or current) or the winding's current lag gives less, and the
joint can still leave its range with the clamp on. The metrics count such samples
(``limit_violated_steps``) and ``arm4dof run`` warns of them. Without a motor on a joint (a_max not
finite and positive) only d / tau applies.

The gradient and the clamp are compiled kernels (``controllers/_limits.pyx``, built at install) that
loop over the batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from .compiled import kernels
from .errors import ControllerInputError, check_gain

_limits = kernels("controllers._limits")  # controllers/_limits.pyx, compiled at install

__all__ = ["ACCELERATION_LIMIT_GAIN_PER_S2", "D_MIN", "VELOCITY_LIMIT_GAIN_PER_S", "JointLimits", "add_cost", "braking_deceleration", "check_limit_options", "clamp_acceleration", "limit_cost",
           "limit_gradient", "limit_margin_rad"]

#: Smallest normalised distance the gradient is evaluated at: past it (or past the limit) the push
#: stays at its value there, (1 / D_MIN - 1 / d0) / r, instead of growing to infinity.
D_MIN = 1e-2
#: tau of the clamp [s]: the time over which a joint may close the distance left to its limit.
BRAKE_S = 0.02
#: s of the clamp's a_max = s N K i_max / M_jj: the share of a joint's largest drive torque the clamp
#: plans to brake with (module docstring: 0.8-0.9 held both the Panda's and the human-range arm's eq 64).
DECEL_SHARE = 0.85
#: Default ``limit_gain`` [1/s] of the criteria that resolve a joint velocity (or displacement per step).
VELOCITY_LIMIT_GAIN_PER_S = 1.0
#: Default ``limit_gain`` [1/s^2] of the criteria that resolve a joint acceleration (or a torque).
ACCELERATION_LIMIT_GAIN_PER_S2 = 50.0


@dataclass(frozen=True)
class JointLimits:
    """The ranges of a model's dofs, ``(n,)`` each: ``low_rad``/``high_rad`` [rad, or m for a slide] and
    ``limited`` (False: no range, its entries are -inf/+inf). ``any`` is whether one dof is limited.
    The fields are stored as C-ordered float64 and bool arrays, the layout the compiled kernels read."""

    low_rad: NDArray
    high_rad: NDArray
    limited: NDArray

    @classmethod
    def of_model(cls, model: mujoco.MjModel) -> "JointLimits":
        """The limits ``jnt_range`` gives the limited joints (``jnt_limited``), one entry per dof."""
        joint = model.dof_jntid
        limited = model.jnt_limited[joint].astype(bool)
        low = np.where(limited, model.jnt_range[joint, 0], -np.inf)
        high = np.where(limited, model.jnt_range[joint, 1], np.inf)
        return cls(low_rad=low, high_rad=high, limited=limited)

    def __post_init__(self) -> None:
        for name in ("low_rad", "high_rad"):
            object.__setattr__(self, name, np.ascontiguousarray(getattr(self, name), dtype=np.float64))
        object.__setattr__(self, "limited", np.ascontiguousarray(self.limited, dtype=np.bool_))
        object.__setattr__(self, "_any", bool(self.limited.any()))  # read every control step

    @property
    def any(self) -> bool:
        """Whether any dof is limited."""
        return self._any


def limit_gradient(q: NDArray, low: NDArray, high: NDArray, limited: NDArray, margin: float, out: NDArray) -> None:
    """dP/dq of one sample (module docstring) into ``out`` ``(n,)``; 0 on unlimited joints.

        dP/dq_j = sgn(q_j - c_j) (1 / d_j - 1 / d0) / r_j,   d_j = max(1 - |q_j - c_j| / r_j, D_MIN)

    ``q``, ``low``, ``high`` and ``out`` are C-ordered float64 ``(n,)``, ``limited`` bool ``(n,)``; ``margin`` is d0.
    """
    _limits.limit_gradient(q, low, high, limited, float(margin), D_MIN, out)


def limit_cost(limits: JointLimits, q: NDArray, gain: float, margin: float,
               metric: NDArray | None = None) -> NDArray | None:
    """The linear cost c = ``gain`` diag(``metric``) dP/dq ``(B, n)`` of the barrier at joint angles ``q``
    (``metric`` the criterion's W, ``(n, n)`` or ``(B, n, n)``; None: the identity), or None (no cost)
    when no dof is limited or the gain is 0."""
    if not limits.any or gain == 0.0:
        return None
    cost = _limits.limit_cost(np.ascontiguousarray(q, dtype=np.float64), limits.low_rad, limits.high_rad,
                              limits.limited, float(margin), D_MIN, float(gain))
    if metric is None:
        return cost
    return np.einsum("ii->i" if metric.ndim == 2 else "bii->bi", metric) * cost


def add_cost(offset: NDArray | None, cost: NDArray | None) -> NDArray | None:
    """``offset + cost`` where either may be None (no linear cost)."""
    if cost is None:
        return offset
    return cost if offset is None else offset + cost


def braking_deceleration(torque_limit_nm: NDArray, mass: NDArray) -> NDArray:
    """a_max = :data:`DECEL_SHARE` N K i_max / M_jj [rad/s^2] ``(B, n)`` for the joints' largest drive
    torques ``(n,)`` [N m] and the inertia ``mass`` ``(B, n, n)`` [kg m^2] (module docstring)."""
    return DECEL_SHARE * torque_limit_nm / np.einsum("bii->bi", mass)


def clamp_acceleration(limits: JointLimits, q: NDArray, qd: NDArray, qdd: NDArray, h_s: float,
                       decel_rad_s2: NDArray) -> tuple[NDArray, NDArray]:
    """The hard clamp (module docstring): ``qdd`` ``(B, n)`` [rad/s^2] clipped so that the next velocity
    towards a limit is at most v_max(d) (the next Euler step stays inside the limits, and braking starts
    while ``decel_rad_s2`` ``(B, n)``, a_max of :func:`braking_deceleration`, can stop the joint), and per
    sample whether it clipped anything ``(B,)``."""
    q, qd, qdd, decel = (np.ascontiguousarray(a, dtype=np.float64) for a in (q, qd, qdd, decel_rad_s2))
    return _limits.clamp(q, qd, qdd, limits.low_rad, limits.high_rad, limits.limited, decel, float(h_s),
                         float(max(BRAKE_S, h_s)))


def limit_margin_rad(limits: JointLimits, q: NDArray) -> NDArray:
    """The smallest distance of any limited joint to its nearest limit [rad, m], ``(B,)``: negative past a
    limit, +inf without a limited joint."""
    lo = np.where(limits.limited, q - limits.low_rad, np.inf)
    hi = np.where(limits.limited, limits.high_rad - q, np.inf)
    return np.minimum(lo, hi).min(axis=-1)


def check_limit_options(gain: float, margin: float) -> tuple[float, float]:
    """``limit_gain`` >= 0 and ``limit_margin`` in (0, 1], checked.

    Raises:
        ControllerInputError: Naming the option.
    """
    gain = check_gain("limit_gain", gain)
    margin = check_gain("limit_margin", margin, positive=True)
    if margin > 1.0:
        raise ControllerInputError(f"limit_margin must be in (0, 1] (a fraction of the half-range), got {margin}")
    return gain, margin

"""What every criterion shares: the reference, the result and the control step.

One control step, for a batch of B simulations (tip feedback and eq 53 are the kernels of
:mod:`arm4dof.controllers.feedback`)::

    State + Reference --criterion--> joint reference (q_r, qd_r, qdd_r)
    qdd* = qdd_r + k_v (qd_r - qd) + k_q (q_r - q)        (joint tracking; k_v = k_q = 0 without it)
    Q_u  = (M + h D) qdd* + qfrc_bias - qfrc_passive       (eq 53: a qdd + Gamma qd qd = Q^a + Q^u)
    Q_u  --motor inversion--> voltages                     (eqs 9-11)

``h D`` is the velocity derivative MuJoCo's integrator folds into the mass
matrix (the motors' reflected viscous friction under Euler), so the realised
acceleration is exactly ``qdd*``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ControllerInputError, check_finite
from .feedback import computed_torque
from .motor import torque_to_voltage
from .pseudoinverse import WeightedPinv
from .robot import Robot
from .state import State

__all__ = ["Reference", "Resolution", "ControlResult", "Controller", "check_gain"]


@dataclass(frozen=True)
class Reference:
    """Task-space reference at the current time, each ``(B, 3)``: x [m], xd [m/s], xdd [m/s^2]."""

    x_m: NDArray
    xd_m_s: NDArray
    xdd_m_s2: NDArray

    def lagged_velocity(self, timestep_s: float) -> NDArray:
        """xd_ref(t - h/2) = xd - h/2 xdd, to first order.

        MuJoCo's semi-implicit Euler advances positions with the new velocity,
        so the velocity in ``qvel`` at time t is the mean velocity of the step
        that ended at t, i.e. the velocity at t - h/2. Comparing it with
        ``xd_ref(t)`` would leave a tracking bias of order h xdd / k.
        """
        return self.xd_m_s - 0.5 * timestep_s * self.xdd_m_s2

    @classmethod
    def of(cls, x_m: ArrayLike, xd_m_s: ArrayLike, xdd_m_s2: ArrayLike, *, batch: int) -> "Reference":
        """Validate and broadcast a reference to ``(batch, 3)``."""
        arrs = []
        for name, v in (("x_m", x_m), ("xd_m_s", xd_m_s), ("xdd_m_s2", xdd_m_s2)):
            a = check_finite(f"reference {name}", v)
            if a.shape not in ((3,), (batch, 3)):
                raise ControllerInputError(f"reference {name} must be (3,) or ({batch}, 3), got {a.shape}")
            arrs.append(np.broadcast_to(a, (batch, 3)))
        return cls(*arrs)


@dataclass(frozen=True)
class Resolution:
    """A criterion's resolved joint reference and diagnostics, ``(B, n)`` / ``(B,)``."""

    q_rad: NDArray
    qd_rad_s: NDArray
    qdd_rad_s2: NDArray
    criterion: NDArray
    damping: NDArray
    track_joint: bool = False
    torque_nm: NDArray | None = None


@dataclass(frozen=True)
class ControlResult:
    """One control step's command and diagnostics, batched.

    Attributes:
        voltage_v: Motor voltages [V], ``(B, n_act)``, inside ``ctrlrange``.
        torque_nm: Joint torques the motors apply with them [N m], ``(B, n_act)``.
        torque_cmd_nm: Joint torques the criterion asked for [N m], ``(B, nv)``.
        q_ref_rad, qd_ref_rad_s, qdd_ref_rad_s2: Resolved joint reference, ``(B, nv)``.
        criterion: Value of the criterion, ``(B,)``.
        damping: Damped-least-squares lambda^2 used, ``(B,)``; 0 away from singularities.
        saturated: Per-actuator voltage or current saturation, ``(B, n_act)``.
        tip_error_m: Reference minus measured tip position [m], ``(B, 3)``.
    """

    voltage_v: NDArray
    torque_nm: NDArray
    torque_cmd_nm: NDArray
    q_ref_rad: NDArray
    qd_ref_rad_s: NDArray
    qdd_ref_rad_s2: NDArray
    criterion: NDArray
    damping: NDArray
    saturated: NDArray
    tip_error_m: NDArray

    @property
    def singular(self) -> NDArray:
        """True where singularity-robust damping was active, ``(B,)``."""
        return self.damping > 0

    @property
    def any_saturated(self) -> NDArray:
        """True where any actuator saturated, ``(B,)``."""
        return self.saturated.any(axis=-1)


def check_gain(name: str, value: float) -> float:
    """Return a finite, non-negative gain or raise ``ValueError`` naming it."""
    if not np.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be finite and >= 0, got {value}")
    return float(value)


class Controller:
    """Base of the criteria: validation, joint tracking, eq 53 and the motor inversion.

    Args:
        robot: The arm.
        kq: Joint position gain for criteria that resolve a joint reference [1/s^2].
        kv: Joint velocity gain [1/s].
        sr_threshold: Smallest singular value below which damping starts.
        sr_max_damping: Largest damping lambda.
    """

    name = "base"

    def __init__(self, robot: Robot, *, kq: float = 400.0, kv: float = 40.0,
                 sr_threshold: float = 0.04, sr_max_damping: float = 0.04) -> None:
        self.robot = robot
        self.kq, self.kv = check_gain("kq", kq), check_gain("kv", kv)
        self.pinv = WeightedPinv(threshold=sr_threshold, max_damping=sr_max_damping)

    def reset(self) -> None:
        """Forget any internal reference (stateful criteria override this)."""

    def start_velocity(self, state: State, ref: Reference) -> NDArray:
        """Joint velocity the criterion resolves for the reference velocity, ``(B, n)``.

            qd0 = J_W^PI xd_ref(-h/2)    (eq 50 with the criterion's W, identity if it has none)

        Starting a run at this velocity makes the initial state consistent with a
        reference that does not start at rest (eq 90 has xd(0) != 0).
        """
        weight = getattr(self, "weight", np.eye(self.robot.nv))
        xd = ref.lagged_velocity(self.robot.model.opt.timestep)
        return self.pinv.solve(state.jac, weight, np.broadcast_to(xd, state.tip_m.shape)).x

    def resolve(self, state: State, ref: Reference) -> Resolution:
        """Resolve the redundancy; each criterion implements this.

        It runs on inputs that :meth:`__call__` checked (or whose caller vouched for them with
        ``validate=False``), so its pseudoinverse solves pass ``check=False``.
        """
        raise NotImplementedError

    def _check_state(self, state: State) -> None:
        """Raise ``ControllerInputError`` naming any state field of the wrong shape or not finite."""
        b, n, n_act = state.q.shape[0] if state.q.ndim == 2 else -1, self.robot.nv, self.robot.gear.size
        if state.q.shape[-1] != n:
            raise ControllerInputError(f"state has {state.q.shape[-1]} joints, the robot {n}")
        shapes = {"q": (b, n), "qd": (b, n), "current_a": (b, n_act), "mass": (b, n, n),
                  "jac": (b, 3, n), "jac_dot": (b, 3, n), "bias_nm": (b, n), "passive_nm": (b, n),
                  "tip_m": (b, 3)}
        for name, shape in shapes.items():
            value = check_finite(f"state.{name}", getattr(state, name))
            if value.shape != shape:
                raise ControllerInputError(
                    f"state.{name} must have shape {shape} for this {n}-joint robot, got {value.shape}")

    def __call__(self, state: State, ref: Reference, *, validate: bool = True) -> ControlResult:
        """Compute one control step for every simulation in the batch.

        Args:
            state: The batch's state.
            ref: Its reference, each field ``(3,)`` or ``(B, 3)``.
            validate: Check every state field's shape and finiteness and the reference
                (the default). A caller stepping its own trusted arrays, such as the campaign
                runner, which builds ``state`` with :meth:`State.from_batch` from a batch it
                checks for divergence every step and ``ref`` from a validated trajectory,
                passes False to skip these per-step checks; a non-finite input then
                propagates instead of raising ``ControllerInputError``.
        """
        shape = state.tip_m.shape
        if validate:
            self._check_state(state)
            ref = Reference.of(ref.x_m, ref.xd_m_s, ref.xdd_m_s2, batch=state.batch_size)
        elif not (np.shape(ref.x_m) == np.shape(ref.xd_m_s) == np.shape(ref.xdd_m_s2) == shape):
            ref = Reference(*(np.broadcast_to(v, shape) for v in (ref.x_m, ref.xd_m_s, ref.xdd_m_s2)))
        res = self.resolve(state, ref)
        torque = res.torque_nm
        if torque is None:
            kv, kq = (self.kv, self.kq) if res.track_joint else (0.0, 0.0)
            torque = computed_torque(self.robot, state, res.qdd_rad_s2, res.qd_rad_s, res.q_rad, kv=kv, kq=kq)
        cmd = torque_to_voltage(self.robot, state, torque, check=validate)  # trusted inputs: no torque check either
        return ControlResult(
            voltage_v=cmd.voltage_v, torque_nm=cmd.torque_nm, torque_cmd_nm=torque,
            q_ref_rad=res.q_rad, qd_ref_rad_s=res.qd_rad_s, qdd_ref_rad_s2=res.qdd_rad_s2,
            criterion=res.criterion, damping=res.damping, saturated=cmd.saturated,
            tip_error_m=ref.x_m - state.tip_m,
        )

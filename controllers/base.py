"""What every criterion shares: the resolution, the result and the control step.

One control step, for a batch of B simulations (tip feedback and eq 53 are the kernels of
:mod:`arm4dof.controllers.feedback`)::

    State + Reference --criterion--> joint reference (q_r, qd_r, qdd_r)
    qdd* = qdd_r + k_v (qd_r - qd) + k_q (q_r - q)        (joint tracking; k_v = k_q = 0 without it)
    Q_u  = (M + h D) qdd* + qfrc_bias - qfrc_passive       (eq 53: a qdd + Gamma qd qd = Q^a + Q^u)
    Q_u  --motor inversion--> voltages                     (eqs 9-11)

A criterion that says ``ENDS_STEP`` (every one but ``solver="sgn"``'s energy criteria and playback) runs
eq 53 and the motor inversion inside its own kernel call, on the same numbers in the same
order (``controllers/_drive.pxd``), so that the whole step is one compiled call (and a second only where
the joint-limit clamp changes a torque); the general path above stays for the others and for a subclass
or patch with its own ``resolve``.

``h D`` is the velocity derivative MuJoCo's integrator folds into the mass
matrix (the motors' reflected viscous friction under Euler), so the realised
acceleration is exactly ``qdd*``.

On a model with limited joints each criterion adds the barrier of :mod:`~arm4dof.controllers.limits`
to its cost (``limit_gain``, ``limit_margin``), and the step clips ``qdd*`` so that the next state
stays inside the ranges (the last resort, flagged in ``ControlResult.limit_clamped``).

Inputs are checked where they enter: options in the constructors, a state from
outside with :func:`~arm4dof.controllers.state.check_state`, a reference with
:meth:`Reference.of`. The step itself trusts its inputs; a non-finite one propagates.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import mujoco
import numpy as np
from numpy.typing import NDArray

from .errors import ControllerInputError, check_gain
from .feedback import inverse_dynamics
from .limits import (VELOCITY_LIMIT_GAIN_PER_S, add_cost, braking_deceleration, check_limit_options, clamp_acceleration,
                     limit_cost)
from .motor import command
from .pseudoinverse import WeightedPinv
from .reference import Reference
from .robot import Robot
from .state import State

__all__ = ["Reference", "Resolution", "ControlResult", "Controller", "check_gain", "consistent_velocity"]


@dataclass(slots=True)  # built every step: a slotted record, read-only by convention
class Resolution:
    """A criterion's resolved joint reference and diagnostics, ``(B, n)`` / ``(B,)`` (the step's own code builds
    it by position, in this order: by name costs a few tenths of a µs more)."""

    q_rad: NDArray
    qd_rad_s: NDArray
    qdd_rad_s2: NDArray
    criterion: NDArray
    damping: NDArray
    track_joint: bool = False
    torque_nm: NDArray | None = None


@dataclass(slots=True)  # built every step: a slotted record, read-only by convention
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
        limit_clamped: Where the hard joint-limit clamp clipped the acceleration, ``(B,)``; None for a
            policy without the clamp (an agent's action).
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
    limit_clamped: NDArray | None = None

    @property
    def singular(self) -> NDArray:
        """True where singularity-robust damping was active, ``(B,)``."""
        return self.damping > 0

    @property
    def any_saturated(self) -> NDArray:
        """True where any actuator saturated, ``(B,)``."""
        return self.saturated.any(axis=-1)


def consistent_velocity(pinv: WeightedPinv, robot: Robot, state: State, ref: Reference,
                        weight: NDArray | None = None) -> NDArray:
    """qd0 = J_W^PI xd_ref(-h/2) (eq 50 with W, identity if None), ``(B, n)``: the joint velocity on
    the reference, so that a run starts consistent with a reference not at rest (eq 90)."""
    w = np.eye(robot.nv) if weight is None else weight
    xd = ref.lagged_velocity(robot.timestep_s)
    return pinv.solve(state.jac, w, np.array(np.broadcast_to(xd, state.tip_m.shape))).x  # writeable, as every b


class Controller:
    """Base of the criteria: joint tracking, eq 53 and the motor inversion.

    Args:
        robot: The arm.
        kq: Joint position gain for criteria that resolve a joint reference [1/s^2].
        kv: Joint velocity gain [1/s].
        sr_threshold: Smallest singular value below which damping starts (> 0).
        sr_max_damping: Largest damping lambda (> 0).
        limit_gain: g of the joint-limit barrier's cost c = g W dP/dq (:mod:`~arm4dof.controllers.limits`): the
            null-space push g dP/dq in the criterion's joint variable, [1/s] for a velocity-level criterion
            (default :data:`~arm4dof.controllers.limits.VELOCITY_LIMIT_GAIN_PER_S`), [1/s^2] for an
            acceleration- or torque-level one (whose signature sets its own default); None: the class's
            :attr:`LIMIT_GAIN`. No effect on a model without limited joints.
        limit_margin: d0, the normalised distance to a limit where the barrier starts, in (0, 1].
        limit_clamp: Whether the hard clamp may clip qdd* on a model with limited joints (default True;
            False shows what the criterion alone does).

    Raises:
        ControllerInputError: Naming an option that is not a finite number in range, or a robot that is
            not a :class:`~arm4dof.controllers.robot.Robot`.
    """

    name = "base"
    #: Default ``limit_gain`` of this criterion [1/s] (velocity level; the acceleration level's is in 1/s^2).
    LIMIT_GAIN = VELOCITY_LIMIT_GAIN_PER_S
    #: Whether the criterion's kernel can end the step itself, eq 53 and the motor inversion in the same compiled
    #: call as the resolution: its ``_resolve(state, ref, drive=True)`` then returns the resolution with that
    #: call's ``(qdd*, Q_u, voltage, applied, saturated, tip_error)`` (see :meth:`drive_args`).
    ENDS_STEP = False
    _ends_with = None  # the resolve of the class that said ENDS_STEP (__init_subclass__)

    def __init__(self, robot: Robot, *, kq: float = 400.0, kv: float = 40.0,
                 sr_threshold: float = 0.04, sr_max_damping: float = 0.04, limit_gain: float | None = VELOCITY_LIMIT_GAIN_PER_S,
                 limit_margin: float = 0.25, limit_clamp: bool = True) -> None:
        if not isinstance(robot, Robot):
            hint = ": wrap it as arm4dof.controllers.Robot(model)" if isinstance(robot, mujoco.MjModel) else ""
            raise ControllerInputError(f"robot must be an arm4dof.controllers.Robot, got {type(robot).__name__}{hint}")
        self.robot = robot
        self.kq, self.kv = check_gain("kq", kq), check_gain("kv", kv)
        self.limit_gain, self.limit_margin = check_limit_options(
            self.LIMIT_GAIN if limit_gain is None else limit_gain, limit_margin)
        if not isinstance(limit_clamp, (bool, np.bool_)):
            raise ControllerInputError(f"limit_clamp must be true or false, got {limit_clamp!r}")
        self.limit_clamp = bool(limit_clamp)
        self.pinv = WeightedPinv(threshold=check_gain("sr_threshold", sr_threshold, positive=True),
                                 max_damping=check_gain("sr_max_damping", sr_max_damping, positive=True))

    def __init_subclass__(cls, **kwargs) -> None:
        """Note the ``resolve`` that a class saying ``ENDS_STEP`` stands for: a subclass or a patch with another
        ``resolve`` ends the step the general way, so that its own resolution is the one used. A class that
        says it with a ``resolve`` of its own but an inherited ``_resolve`` (the kernel call, which would skip that
        ``resolve``) stands for none."""
        super().__init_subclass__(**kwargs)
        if cls.__dict__.get("ENDS_STEP"):
            own_call = "_resolve" in cls.__dict__ or "resolve" not in cls.__dict__
            cls._ends_with = cls.resolve if own_call else None

    def options(self) -> dict[str, Any]:
        """Every constructor option with the value this controller uses, JSON-able.

        ``"name"`` is the criterion's name and every other key a keyword of the constructor,
        so ``controllers.make(robot=robot, **ctl.options())`` builds an equal controller.
        Matrices and vectors are nested lists of floats.
        """
        return {"name": self.name, "kq": self.kq, "kv": self.kv,
                "sr_threshold": self.pinv.threshold, "sr_max_damping": self.pinv.max_damping,
                "limit_gain": self.limit_gain, "limit_margin": self.limit_margin, "limit_clamp": self.limit_clamp}

    def limit_cost(self, state: State, offset: NDArray | None = None, scale: float = 1.0,
                   metric: NDArray | Callable[[], NDArray] | None = None) -> NDArray | None:
        """``offset`` plus the joint-limit barrier's linear cost ``scale`` g ``metric`` dP/dq at the state's q,
        ``(B, n)``, ``metric`` being the criterion's W (or a function giving it, called only on a limited model;
        None: the identity); ``offset`` unchanged (None: no cost) on a model without limited joints."""
        if not self.robot.limits.any:  # the unlimited arm: nothing to read, nothing added
            return offset
        metric = metric() if callable(metric) else metric
        return add_cost(offset, limit_cost(self.robot.limits, state.q, scale * self.limit_gain,
                                           self.limit_margin, metric))

    def record(self) -> dict[str, Any]:
        """:meth:`options` plus what they resolve to, for the record: ``"W"``, the weight matrix the
        criterion uses, when it has one (a synergy criterion's ``weights`` is only a name)."""
        out = self.options()
        weight = getattr(self, "weight", None)
        if weight is not None:
            out["W"] = np.asarray(weight).tolist()
        return out

    def reset(self, ids: NDArray | None = None) -> None:
        """Forget any internal reference, of simulations ``ids`` only when given (default all): their next
        call starts it again from their measured state (stateful criteria override this)."""

    def start_velocity(self, state: State, ref: Reference) -> NDArray:
        """Joint velocity the criterion resolves for the reference velocity, ``(B, n)``.

            qd0 = J_W^PI xd_ref(-h/2)    (eq 50 with the criterion's W, identity if it has none)

        Starting a run at this velocity makes the initial state consistent with a
        reference that does not start at rest (eq 90 has xd(0) != 0).
        """
        return consistent_velocity(self.pinv, self.robot, state, ref, getattr(self, "weight", None))

    def resolve(self, state: State, ref: Reference) -> Resolution:
        """Resolve the redundancy for a state and a ``(B, 3)`` reference; each criterion implements this."""
        raise NotImplementedError

    def drive_args(self, track_joint: bool) -> tuple:
        """``(h D, motor dofs, motor records, k_v, k_q)``: what a criterion's kernel reads to end the step
        itself (eq 53 with the joint gains when ``track_joint``, else with none, then the motor inversion)."""
        kv, kq = (self.kv, self.kq) if track_joint else (0.0, 0.0)
        return self.robot.h_damping, self.robot.act_dof, self.robot.motor_constants, kv, kq

    def __call__(self, state: State, ref: Reference) -> ControlResult:
        """Compute one control step for every simulation in the batch.

        Args:
            state: The batch's state, finite and of the robot's shapes (see
                :func:`~arm4dof.controllers.state.check_state`).
            ref: Its reference, each field ``(3,)`` or ``(B, 3)`` and finite (see :meth:`Reference.of`).
        """
        ref = ref.broadcast(state.batch_size)
        res, qdd, torque, motors, tip_error = self._step(state, ref)
        clamped = None
        if self.robot.limits.any and self.limit_clamp:
            torque, clamped = self._clamp(state, qdd, torque)
        if motors is None or (clamped is not None and clamped.any()):  # the voltages of a changed torque
            step = command(self.robot, state, torque_nm=torque)
            motors = step.voltage_v, step.torque_nm, step.saturated
        voltage, applied, saturated = motors
        return ControlResult(voltage, applied, torque, res.q_rad, res.qd_rad_s, res.qdd_rad_s2,  # by position:
                             res.criterion, res.damping, saturated, tip_error, clamped)  # 1.3 µs less than by name

    def _step(self, state: State, ref: Reference) -> tuple[Resolution, NDArray, NDArray, tuple | None, NDArray]:
        """The resolution and the end of the step before the clamp: ``(res, qdd, Q_u, motors, x_ref - x)``, qdd the
        acceleration the torque realises (eq 53's qdd*, or the criterion's own: eq 74 for the energy criteria) and
        ``motors`` the ``(voltage, applied, saturated)`` of Q_u, or None where the criterion gave its torque and
        the motors are still to be inverted. One compiled call where the criterion ends the step itself, unless
        a subclass or a patch of the class or of this instance has its own ``resolve``."""
        kind = type(self)
        if self.ENDS_STEP and kind.resolve is kind._ends_with and "resolve" not in self.__dict__:
            res, (qdd_star, torque, voltage, applied, saturated, tip_error) = self._resolve(state, ref, True)
            return res, qdd_star if res.track_joint else res.qdd_rad_s2, torque, (voltage, applied, saturated), \
                tip_error
        res = self.resolve(state, ref)
        if res.torque_nm is not None:
            return res, res.qdd_rad_s2, res.torque_nm, None, ref.x_m - state.tip_m
        kv, kq = (self.kv, self.kq) if res.track_joint else (0.0, 0.0)  # eq 53 and its voltages in one pass
        step = command(self.robot, state, qdd_r=res.qdd_rad_s2, qd_r=res.qd_rad_s, q_r=res.q_rad, kv=kv, kq=kq)
        return (res, step.qdd_rad_s2 if res.track_joint else res.qdd_rad_s2, step.torque_cmd_nm,
                (step.voltage_v, step.torque_nm, step.saturated), ref.x_m - state.tip_m)

    def _clamp(self, state: State, qdd: NDArray, torque: NDArray) -> tuple[NDArray, NDArray]:
        """The torque with the joint acceleration ``qdd`` it realises (eq 53's qdd*) clipped by
        :func:`~arm4dof.controllers.limits.clamp_acceleration` where the next state would leave a range,
        and the torque that realises the clipped one there; and where it was clipped ``(B,)``."""
        decel = braking_deceleration(self.robot.joint_torque_limit_nm, state.mass)
        clipped, clamped = clamp_acceleration(self.robot.limits, state.q, state.qd, qdd,
                                              self.robot.timestep_s, decel)
        if clamped.any():
            torque = np.where(clamped[:, None], inverse_dynamics(self.robot, state, clipped), torque)
        return torque, clamped

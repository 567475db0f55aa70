"""Tip feedback and eq 53, shared by every criterion, over the batch (eq 53 is computed by
:func:`~arm4dof.controllers.motor.command`, in the kernel that also inverts the motors).

    xd*  = xd_ref(t - h/2) + k_x (x_ref - x)                       (velocity-level criteria)
    xdd* = xdd_ref + k_d (xd_ref(t - h/2) - xd) + k_p (x_ref - x)  (acceleration-level ones)
    Q_u  = (M + h D) qdd* + qfrc_bias - qfrc_passive               (eq 53)
"""

from __future__ import annotations

from numpy.typing import NDArray

from .compiled import as_c_float64, kernels
from .motor import command
from .reference import Reference
from .robot import Robot
from .state import State

_feedback = kernels("controllers._feedback")  # controllers/_feedback.pyx, compiled at install

__all__ = ["FEEDBACK_GAINS", "task_commands", "inverse_dynamics", "computed_torque"]

#: Every option of a criterion that multiplies a tracking error: the tip's (k_x, k_p, k_d), the joint
#: reference's (k_q, k_v) and the synergy constraint's (k_f). All at 0 is the open-loop scheme of the
#: paper. ``null_damping`` is not one: it damps self-motion (eq 63's missing term), not an error.
FEEDBACK_GAINS = ("kx", "kp", "kd", "kq", "kv", "kf")


def task_commands(state: State, ref: Reference, timestep_s: float, *, kx: float = 0.0, kd: float = 0.0,
                  kp: float = 0.0) -> tuple[NDArray, NDArray]:
    """Commanded tip velocity and acceleration with feedback on the tip, ``(B, 3)`` each.

        xd* = xd_ref(t - h/2) + k_x (x_ref - x),   xdd* = xdd_ref + k_d (xd_ref(t - h/2) - xd) + k_p (x_ref - x)

    with the lagged reference velocity of :meth:`Reference.lagged_velocity`. The velocity
    criteria use (k_x, k_d = k_x, k_p = 0), the acceleration-level ones (k_d, k_p).
    """
    return _feedback.task_commands(*ref.rows(), as_c_float64(state.tip_m), as_c_float64(state.tip_velocity_m_s),
                                   0.5 * timestep_s, kx, kd, kp)


def inverse_dynamics(robot: Robot, state: State, qdd: NDArray) -> NDArray:
    """Joint torque that realises ``qdd`` in the next step (eq 53).

        Q_u = (M + h D) qdd + qfrc_bias - qfrc_passive
    """
    return computed_torque(robot, state, qdd, state.qd, state.q, kv=0.0, kq=0.0)


def computed_torque(robot: Robot, state: State, qdd_r: NDArray, qd_r: NDArray, q_r: NDArray, *,
                    kv: float, kq: float) -> NDArray:
    """Eq 53 for the joint reference tracked with gains k_v [1/s] and k_q [1/s^2], ``(B, n)`` [N m].

        qdd* = qdd_r + k_v (qd_r - qd) + k_q (q_r - q),   Q_u = (M + h D) qdd* + qfrc_bias - qfrc_passive

    (:func:`~arm4dof.controllers.motor.command` computes it, with the voltages of the control step.)
    """
    return command(robot, state, qdd_r=qdd_r, qd_r=qd_r, q_r=q_r, kv=kv, kq=kq, invert=False).torque_cmd_nm

"""The whole-reach problem by direct transcription, solved with IPOPT through CasADi.

Unknowns: the knots q_k, qd_k, qdd_k (k = 0..N, t_k = k T / N) of a C^2 piecewise-cubic joint path
(constant jerk on each interval), so the path's own kinematics hold exactly between the knots::

    qd_k+1 = qd_k + dt (qdd_k + qdd_k+1) / 2,   q_k+1 = q_k + dt qd_k + dt^2 (2 qdd_k + qdd_k+1) / 6

The torque tau_p is a variable at each quadrature point p (three Gauss-Legendre points per interval,
:mod:`.costs`), tied to eq 2 solved for Q^u (:class:`~.model.SymbolicArm`) by an equality: no forward
dynamics to integrate, so the discretisation is the cost's quadrature and the path constraint,
which holds at the knots only (between them the spline strays from the path). Constraints::

    q_0 = q0 (the local runs' start),  J(q0) qd_0 = xd_ref(0)      (qd_0 free on the reach; qd_N free)
    tip(q_k) = x_ref(t_k),  k = 1..N                               (eq 90 at every knot)
    tau_p = a(q_p) qdd_p + bias(q_p, qd_p) + D qd_p                (eq 2)
    |tau_p| <= N K i_max,  u_p = R i_p + L di_p/dt + K N qd_p in ctrlrange,  i_p = tau_p / (N K)
                                                 (eqs 9-11; di/dt from :func:`~.costs.torque_rate`)

Why this scheme rather than trapezoidal or Hermite-Simpson collocation of the forward dynamics: the
costs need the jerk and d tau/dt, which a state (q, qd) with torque controls does not give without
more states; the spline gives them, its kinematics hold exactly, and eq 2 is explicit in it. The
problem is not convex (the kinematics), so IPOPT returns a local optimum of the whole-reach problem;
it starts from the local run's path.
"""

from __future__ import annotations

import contextlib
import io
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from arm4dof.controllers.errors import check_int_in
from arm4dof.controllers.playback import JointSpline
from arm4dof.errors import Interrupted, SolverError, UsageError

from . import require_casadi
from .costs import GAUSS_FRACTIONS, gauss_points, path_cost, power, torque_rate

__all__ = ["SolverSettings", "Optimum", "solve_whole_reach", "spline_points", "check_problem", "MAX_INTERVALS",
           "MIN_DURATION_S", "END_RULES"]

#: How the path may end at T: ``free`` (qd(T), qdd(T) free: the tip is at rest on eq 90, the joints may still
#: move in the null space) or ``rest`` (qd(T) = 0, the joints at rest, as the rest-to-rest motor-control models).
#: qdd(T) = 0 as well is infeasible here: the azimuth joint alone carries eq 90's azimuth, so its spline is
#: fixed by the tip at the knots up to one free number, which J qd(0) = xd_ref(0) and qd(T) = 0 already take.
END_RULES = ("free", "rest")

#: Most intervals N of one problem (3 (N+1) n unknowns; 2000 at n = 4 is 24 000).
MAX_INTERVALS = 2000
#: Shortest reach T [s] the problem takes: at 0.5 s the paper's reach already asks more current than the
#: motors have (IPOPT reports it infeasible), and at 2 ms IPOPT spent 10 minutes to say so.
MIN_DURATION_S = 0.1
#: Points of eq 90 checked against :meth:`~arm4dof.controllers.robot.Robot.out_of_reach` before any work.
_REACH_CHECK_POINTS = 201


def check_problem(robot, reach, intervals) -> None:
    """What makes a whole-reach problem unsolvable, found before any work: N not an integer in
    [2, MAX_INTERVALS], T below MIN_DURATION_S, an interval T / N shorter than the physics step h, or a
    point of eq 90 (bump included) that no q reaches.

    Raises:
        UsageError: Naming the one that failed.
    """
    check_int_in("intervals", intervals, 2, MAX_INTERVALS, shown=f"[2, {MAX_INTERVALS}]")
    duration, h = float(np.asarray(reach.duration_s)), float(robot.model.opt.timestep)
    if duration < MIN_DURATION_S:
        raise UsageError(f"the reach's duration must be at least {MIN_DURATION_S:g} s, got {duration:g} s")
    if duration / intervals < h:
        raise UsageError(f"an interval T / N = {duration / intervals:g} s is shorter than the physics step "
                         f"{h:g} s; use at most {int(duration / h)} intervals")
    times = np.linspace(0.0, duration, _REACH_CHECK_POINTS)
    far = robot.out_of_reach(reach(times)[0])
    if far.any():
        k = int(np.argmax(far))
        raise UsageError(f"eq 90 leaves the arm's reach at t = {times[k]:.3g} s (x_ref = "
                         f"{np.round(reach(times[k:k + 1])[0][0], 3).tolist()} m): no joint angles reach it")


@dataclass(frozen=True)
class SolverSettings:
    """IPOPT's settings: ``tol`` (its overall tolerance), ``constr_viol_tol`` (constraint violation,
    [m] for the path), ``max_iter`` and ``max_wall_time_s`` (IPOPT's ``max_wall_time`` [s]): the caps of
    one solve, past which it stops with status Maximum_Iterations_Exceeded or Maximum_WallTime_Exceeded; and
    IPOPT's acceptable level (IPOPT's defaults, named here): after ``acceptable_iter`` iterations within
    ``acceptable_tol`` and ``acceptable_constr_viol_tol`` [m for the path] it stops with Solved_To_Acceptable_Level,
    which CasADi counts as solved, so the optimum then meets only these."""

    tol: float = 1e-10
    constr_viol_tol: float = 1e-11
    max_iter: int = 500
    max_wall_time_s: float = 1800.0
    acceptable_tol: float = 1e-6
    acceptable_constr_viol_tol: float = 1e-2
    acceptable_iter: int = 15

    def options(self) -> dict:
        return {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": self.tol,
                "ipopt.constr_viol_tol": self.constr_viol_tol, "ipopt.max_iter": self.max_iter,
                "ipopt.max_wall_time": self.max_wall_time_s, "ipopt.acceptable_tol": self.acceptable_tol,
                "ipopt.acceptable_constr_viol_tol": self.acceptable_constr_viol_tol,
                "ipopt.acceptable_iter": self.acceptable_iter}


@dataclass
class Optimum:
    """A solved whole-reach problem: the knots ``(N+1, n)``, its cost and the solver's record."""

    criterion: str
    time_s: NDArray
    q_rad: NDArray
    qd_rad_s: NDArray
    qdd_rad_s2: NDArray
    objective: float
    status: str
    iterations: int
    wall_s: float
    node_path_error_max_m: float
    stats: dict = field(default_factory=dict)

    def spline(self) -> JointSpline:
        return JointSpline(self.time_s, self.q_rad, self.qd_rad_s, self.qdd_rad_s2)


def spline_points(ca, q, qd, qdd, dt: float, fraction: float):
    """The C^2 piecewise cubic through the knots ``(n, N+1)`` at ``fraction`` of every interval: q, qd, qdd,
    qddd, ``(n, N)`` each, linear in the knots (symbols or numbers)."""
    s, jerk = fraction * dt, ca.diff(qdd, 1, 1) / dt
    q0, qd0, qdd0 = q[:, :-1], qd[:, :-1], qdd[:, :-1]
    return (q0 + s * qd0 + s**2 / 2 * qdd0 + s**3 / 6 * jerk, qd0 + s * qdd0 + s**2 / 2 * jerk,
            qdd0 + s * jerk, jerk)


def _motor_limits(ca, opti, robot, tau, tau_rate, qd) -> None:
    """|tau| <= |N| K i_max and the terminal voltage inside ``ctrlrange`` at every point, per actuator."""
    limits = robot.joint_torque_limit_nm
    for a, dof in enumerate(robot.act_dof):
        n_k = robot.gear[a] * robot.motorconst[a]
        limit = limits[dof]
        if np.isfinite(limit):
            opti.subject_to(opti.bounded(-limit, tau[dof, :], limit))
        volts = (robot.resistance_ohm[a] * tau[dof, :] + robot.inductance_h[a] * tau_rate[dof, :]) / n_k \
            + n_k * qd[dof, :]
        low, high = robot.ctrlrange_v[a]
        opti.subject_to(opti.bounded(low, volts, high))


@contextlib.contextmanager
def _signals_noted():
    """Note SIGINT and SIGTERM (then call the handler there was) while IPOPT runs: a signal reaches IPOPT's
    callbacks as an exception that CasADi turns into a failed solve (NonIpopt_Exception_Thrown) without
    its signal, so the solve's caller asks the note instead. Off the main thread, nothing is noted."""
    noted: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield noted
        return
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def note(signum, frame):
        noted.append(signum)
        handler = previous[signum]
        if callable(handler):
            handler(signum, frame)
        elif handler == signal.SIG_DFL:
            raise Interrupted(signum)

    for s in previous:
        if previous[s] != signal.SIG_IGN:
            signal.signal(s, note)
    try:
        yield noted
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def _transcribe(ca, criterion, robot, arm, reach, q0, grid, costs, guess, end="free"):
    """The Opti problem of the module docstring, its knot variables (q, qd, qdd) and x_ref at the knots."""
    n, intervals, dt = robot.nv, grid.size - 1, grid[1] - grid[0]
    x_ref, xd_ref, _ = reach(grid)
    opti = ca.Opti()
    q, qd, qdd = (opti.variable(n, intervals + 1) for _ in range(3))
    opti.subject_to(qd[:, 1:] == qd[:, :-1] + dt * (qdd[:, :-1] + qdd[:, 1:]) / 2)
    opti.subject_to(q[:, 1:] == q[:, :-1] + dt * qd[:, :-1] + dt**2 * (2 * qdd[:, :-1] + qdd[:, 1:]) / 6)
    opti.subject_to(q[:, 0] == ca.DM(q0))
    opti.subject_to(arm.tip_jacobian(ca.DM(q0)) @ qd[:, 0] == ca.DM(xd_ref[0]))
    opti.subject_to(arm.tip.map(intervals)(q[:, 1:]) == ca.DM(x_ref[1:].T))
    if end == "rest":
        opti.subject_to(qd[:, -1] == 0)
    points = _at_points(ca, (q, qd, qdd), dt)
    _, c = gauss_points(intervals, grid[-1])
    tau = opti.variable(n, c.size)  # eq 2 as a constraint on variables: the costs and limits are simple in them
    opti.subject_to(tau == arm.torque.map(c.size)(*points[:3]))
    _motor_limits(ca, opti, robot, tau, torque_rate(tau, dt), points[1])
    slack = None
    if criterion == "energy":  # |p^T tau| exactly: s >= p^T tau and s >= -p^T tau, and s is minimised
        slack = opti.variable(1, c.size)
        opti.subject_to(opti.bounded(-slack, power(points[1], tau, costs["w"]), slack))
    opti.minimize(path_cost(criterion, arm, c, *points, abs_power=slack, tau=tau, **costs))
    start = [ca.DM(v) for v in (guess if guess is not None else (
        np.tile(q0[:, None], intervals + 1), np.zeros((n, intervals + 1)), np.zeros((n, intervals + 1))))]
    guess_points = _at_points(ca, start, dt)
    guess_tau = arm.torque.map(c.size)(*guess_points[:3])
    for var, value in zip((q, qd, qdd, tau), (*start, guess_tau)):
        opti.set_initial(var, value)
    if slack is not None:
        opti.set_initial(slack, ca.fabs(power(guess_points[1], guess_tau, costs["w"])))
    return opti, (q, qd, qdd), x_ref


def _at_points(ca, knots, dt: float) -> list:
    """The spline of ``knots`` (q, qd, qdd) at the quadrature points: q, qd, qdd, qddd, ``(n, 3N)`` each."""
    return [ca.horzcat(*parts) for parts in zip(*(spline_points(ca, *knots, dt, f) for f in GAUSS_FRACTIONS))]


def solve_whole_reach(criterion: str, robot, arm, reach, q0: NDArray, *, intervals: int, weight: NDArray,
                      energy_weight: NDArray, w: NDArray, guess: tuple[NDArray, NDArray, NDArray] | None = None,
                      settings: SolverSettings = SolverSettings(), end: str = "free") -> Optimum:
    """Minimise ``criterion``'s whole-reach cost (:func:`~.costs.path_cost`) along ``reach`` (module docstring).

    Args:
        robot: The :class:`~arm4dof.controllers.robot.Robot`; arm: its :class:`~.model.SymbolicArm`.
        reach: A :class:`~arm4dof.envs.core.trajectory.HumanLikeReach` of one reach (scalar T).
        q0: Start angles [rad]. intervals: N. weight, energy_weight, w: as :func:`~.costs.path_cost`.
        guess: Start knots (q, qd, qdd), ``(n, N+1)`` each; default q0 at rest.
        end: One of :data:`END_RULES`.

    Raises:
        UsageError: On a bad N, T or reach (:func:`check_problem`). SolverError: When IPOPT does not solve it, with its status.
    """
    ca = require_casadi()
    check_problem(robot, reach, intervals)
    if end not in END_RULES:
        raise UsageError(f"end must be one of {END_RULES}, got {end!r}")
    grid = np.linspace(0.0, float(np.asarray(reach.duration_s)), intervals + 1)
    opti, knots, x_ref = _transcribe(ca, criterion, robot, arm, reach, q0, grid,
                                     dict(weight=weight, energy_weight=energy_weight, w=w), guess, end)
    opti.solver("ipopt", settings.options())
    began = time.perf_counter()
    said = io.StringIO()  # CasADi's own lines: dropped after a signal (its KeyboardInterruptException), else kept
    try:
        with _signals_noted() as noted, contextlib.redirect_stderr(said):
            sol = opti.solve()
    except RuntimeError:
        if noted:
            raise Interrupted(noted[0]) from None
        sys.stderr.write(said.getvalue())
        stats = opti.stats()
        raise SolverError(f"IPOPT did not solve the whole-reach {criterion} problem: status "
                          f"{stats.get('return_status', 'unknown')} after {stats.get('iter_count', '?')} iterations "
                          f"(N = {intervals})") from None
    wall = time.perf_counter() - began
    sys.stderr.write(said.getvalue())
    knots = [np.asarray(sol.value(v)).reshape(robot.nv, intervals + 1) for v in knots]
    tip = np.asarray(arm.tip.map(intervals + 1)(knots[0])).T
    stats = sol.stats()
    return Optimum(criterion=criterion, time_s=grid, q_rad=knots[0].T, qd_rad_s=knots[1].T, qdd_rad_s2=knots[2].T,
                   objective=float(sol.value(opti.f)), status=str(stats["return_status"]),
                   iterations=int(stats["iter_count"]), wall_s=wall,
                   node_path_error_max_m=float(np.linalg.norm(tip - x_ref, axis=1).max()))

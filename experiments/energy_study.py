"""Eq 64 along a run, and the paper's sgn fixed point (eqs 70-72) against the exact solver.

:class:`Eq64Probe` is a sink on a rollout of any criterion: at every step it poses eq 64 as
printed (kappa = 0) at the run's state, with the run's W, w and task gains, solves it exactly
and with the sgn iteration, and compares both with the eq 64 cost of the torque the run
commanded. :func:`random_states` poses the same problem at random states of the arm.

    python -m arm4dof.experiments.energy_study [--states 2000] [--seed 0]

prints the sgn iteration's behaviour over the paper's reach and over random states, and the
eq 64 cost of ``energy_regularised``'s torque against the optimum at the same states.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import NDArray

from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.controllers.energy import EnergyController, eq64_cost, solve_energy_qp, solve_energy_sgn
from arm4dof.controllers.reference import Reference
from arm4dof.controllers.state import State
from arm4dof.envs.core.rollout import StepRecord
from arm4dof.experiments.argtypes import positive_int

__all__ = ["Eq64Probe", "SgnTally", "random_states", "main"]


@dataclass
class SgnTally:
    """Per solved problem: the sgn solves after Q(0), whether it cycled, the exact solver's case
    (1: Q+, -1: Q-, 0: the kink), and the relative eq 64 cost gap (sgn - exact) / exact."""

    iterations: list[int] = field(default_factory=list)
    cycled: list[bool] = field(default_factory=list)
    case: list[int] = field(default_factory=list)
    gap: list[float] = field(default_factory=list)

    def add(self, iterations: NDArray, cycled: NDArray, case: NDArray, gap: NDArray) -> None:
        self.iterations += iterations.tolist()
        self.cycled += cycled.tolist()
        self.case += case.tolist()
        self.gap += gap.tolist()

    def summary(self) -> dict:
        """Counts and gaps: how many converged after 0, 1, 2, ... solves, cycled, and the gaps."""
        it, cyc, case, gap = (np.asarray(v) for v in (self.iterations, self.cycled, self.case, self.gap))
        fixed = ~cyc
        return {"problems": int(len(it)), "cycled": int(cyc.sum()), "kink_cases": int((case == 0).sum()),
                "cycled_exactly_at_the_kink": bool(np.array_equal(cyc, case == 0)),
                "iterations": {int(k): int((it[fixed] == k).sum()) for k in np.unique(it[fixed])},
                "max_gap_at_fixed_points": float(np.abs(gap[fixed]).max()) if fixed.any() else 0.0,
                "median_gap_when_cycled": float(np.median(gap[cyc])) if cyc.any() else 0.0,
                "max_gap_when_cycled": float(gap[cyc].max()) if cyc.any() else 0.0}


def _solve_both(ctrl: EnergyController, state: State, ref: Reference, tally: SgnTally) -> tuple[NDArray, NDArray]:
    """Eq 64 at ``state`` by both solvers; tally the sgn iteration; return (optimum cost, p)."""
    qp = ctrl.problem(state, ref)
    exact, case, _ = solve_energy_qp(ctrl.pinv, qp.a, qp.b, qp.weight, qp.p, qp.c)
    sgn, iterations, cycled, _ = solve_energy_sgn(ctrl.pinv, qp.a, qp.b, qp.weight, qp.p, qp.c)
    best = eq64_cost(exact, ctrl.weight, qp.p)
    gap = (eq64_cost(sgn, ctrl.weight, qp.p) - best) / np.maximum(best, 1e-300)
    tally.add(iterations, cycled, case, gap)
    return best, qp.p


class Eq64Probe:
    """A sink: eq 64 as printed at every state of a run (see the module docstring).

    Args:
        robot: The run's robot.
        like: The run's controller; its W, w, kp, kd and damping options pose the problem
            (a criterion without them poses it with the defaults).
    """

    def __init__(self, robot: controllers.Robot, like: controllers.Controller | None = None) -> None:
        keys = ("weight", "w", "kp", "kd", "kq", "kv", "sr_threshold", "sr_max_damping")
        options = {k: v for k, v in (like.options() if like is not None else {}).items() if k in keys}
        self.ctrl = EnergyController(robot, regularisation=0.0, **options)
        self._tally, self.run_cost, self.optimum = SgnTally(), [], []
        self._states: list[State] = []  # the run's states, references and torques, solved together
        self._refs: list[Reference] = []
        self._torques: list[NDArray] = []

    def __call__(self, record: StepRecord) -> None:
        self._states.append(_copy_state(record.state))
        self._refs.append(Reference(*(np.array(v, dtype=float) for v in
                                      (record.ref.x_m, record.ref.xd_m_s, record.ref.xdd_m_s2))))
        self._torques.append(np.array(record.result.torque_cmd_nm, dtype=float))

    def _solve(self) -> None:
        """Solve eq 64 at the states taken since the last call, as one batch (each member is its own
        problem: the batched solvers treat the rows independently)."""
        if not self._states:
            return
        state, ref = _stack(self._states), Reference(*(np.concatenate([getattr(r, f) for r in self._refs])
                                                        for f in ("x_m", "xd_m_s", "xdd_m_s2")))
        best, p = _solve_both(self.ctrl, state, ref, self._tally)
        self.optimum += best.tolist()
        self.run_cost += eq64_cost(np.concatenate(self._torques), self.ctrl.weight, p).tolist()
        self._states, self._refs, self._torques = [], [], []

    @property
    def tally(self) -> SgnTally:
        """The sgn iteration's tally over every state taken so far."""
        self._solve()
        return self._tally

    def excess(self) -> dict:
        """The run's eq 64 cost over the optimum at the same state, (run - optimum) / optimum."""
        self._solve()
        ratio = (np.asarray(self.run_cost) - self.optimum) / np.maximum(self.optimum, 1e-300)
        return {"median": float(np.median(ratio)), "max": float(ratio.max()), "steps": int(len(ratio))}


def _copy_state(state: State) -> State:
    """``state`` with its own arrays (a rollout's record may reuse its buffers)."""
    return state.replace(**{f: np.array(getattr(state, f)) for f in state.FIELDS})


def random_states(n: int, seed: int = 0, *, model: mujoco.MjModel | None = None) -> tuple[State, Reference]:
    """``n`` random states (q uniform in [-pi, pi], qd normal with 1 rad/s, zero currents) and
    references (the tip where it is, xd and xdd normal with 0.5 m/s and 2 m/s^2)."""
    model = load_model() if model is None else model
    robot, rng, data = controllers.Robot(model), np.random.default_rng(seed), mujoco.MjData(model)
    states = []
    for _ in range(n):
        data.qpos[:] = rng.uniform(-np.pi, np.pi, model.nq)
        data.qvel[:] = rng.normal(0.0, 1.0, model.nv)
        mujoco.mj_forward(model, data)
        states.append(State.from_data(robot, data))
    state = _stack(states)
    ref = Reference(x_m=state.tip_m.copy(), xd_m_s=rng.normal(0.0, 0.5, (n, 3)),
                    xdd_m_s2=rng.normal(0.0, 2.0, (n, 3)))
    return state, ref


def _stack(states: list[State]) -> State:
    first = states[0]
    return first.replace(**{f: np.concatenate([getattr(s, f) for s in states]) for f in first.FIELDS})


def _paper_reach() -> dict:
    """Both energy names on the paper's reach, each with a probe; then eq 64 closed loop with the
    sgn solver against the exact one (q(T) and the largest tip error)."""
    from arm4dof.envs.core import DataStepper, ReachTask, Rollout, TraceSink

    model, out, traces = load_model(), {}, {}
    for name, options in (("energy", {}), ("energy_regularised", {}), ("energy sgn", {"solver": "sgn"})):
        robot = controllers.Robot(model)
        ctrl = controllers.make(name.split()[0], robot, **options)
        probe, trace = Eq64Probe(robot, ctrl), TraceSink(robot)
        task = ReachTask(timestep_s=model.opt.timestep)
        Rollout(DataStepper(model, robot), task, ctrl, sinks=[probe, trace]).run()
        out[name] = {"sgn": probe.tally.summary(), "excess": probe.excess()}
        traces[name] = trace.trace()
    exact, sgn = traces["energy"], traces["energy sgn"]
    out["energy sgn"]["closed_loop"] = {
        "q_final_difference_rad": float(np.abs(sgn.q_rad[-1] - exact.q_rad[-1]).max()),
        "max_tip_error_m": {"exact": float(exact.tip_error_m.max()), "sgn": float(sgn.tip_error_m.max())}}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="the sgn fixed point of eqs 70-72 against the exact solver")
    ap.add_argument("--states", type=positive_int, default=2000, help="random states [count, >= 1]")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    robot = controllers.Robot(load_model())
    tally = SgnTally()
    state, ref = random_states(args.states, args.seed, model=robot.model)
    _solve_both(EnergyController(robot), state, ref, tally)
    for name, found in _paper_reach().items():
        print(f"paper reach, {name}: sgn {found['sgn']}; run's eq 64 cost over the optimum {found['excess']}"
              + (f"; closed loop against the exact solver {found['closed_loop']}" if "closed_loop" in found else ""))
    print(f"{args.states} random states (seed {args.seed}): sgn {tally.summary()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

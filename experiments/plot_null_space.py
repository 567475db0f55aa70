"""Plot of null-space damping: self-motion of the acceleration criterion over repeated reaches.

    python -m arm4dof.experiments.plot_null_space [--out results/null_space.png] [--cycles 5]

The tip moves back and forth along a fixed direction (a sinusoid of amplitude
``AMPLITUDE_M`` and period ``PERIOD_S`` about the paper's start point) for several
cycles, once with eq 63 as printed (``null_damping=0``) and once with the default
null-space damping. It plots the self-motion |qd - J_W^PI J qd| and the joint drift
|q(t) - q(0)|.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray


from arm4dof.controllers.acceleration import AccelerationController
from arm4dof.controllers.robot import Robot
from arm4dof.envs.core import DataStepper, PathTask, Rollout

PERIOD_S = 0.8
AMPLITUDE_M = 0.08
CENTRE_M = np.array([1.0, 1.0, 1.0])
DIRECTION = np.array([0.3, -0.4, 0.2]) / np.linalg.norm([0.3, -0.4, 0.2])


def back_and_forth(t: float) -> tuple[NDArray, NDArray, NDArray]:
    """x, xd, xdd of x(t) = centre + A sin(2 pi t / P) d."""
    w = 2.0 * np.pi / PERIOD_S
    s, c = np.sin(w * t), np.cos(w * t)
    return (CENTRE_M + AMPLITUDE_M * s * DIRECTION, AMPLITUDE_M * w * c * DIRECTION,
            -AMPLITUDE_M * w * w * s * DIRECTION)


class _SelfMotion:
    """Sink: per sample, q, |qd - J_W^PI J qd| (the W-self-motion), the tip error and saturation."""

    def __init__(self, controller: AccelerationController) -> None:
        self.controller = controller
        self.log: dict[str, list] = {k: [] for k in ("time_s", "q", "self_motion", "tip_error_m", "saturated")}

    def __call__(self, record) -> None:
        s, r, ctl = record.state, record.result, self.controller
        task_part = ctl.pinv.solve(s.jac, ctl.weight, s.tip_velocity_m_s).x
        for key, value in (("time_s", s.time_s[0]), ("q", s.q[0]), ("self_motion", np.linalg.norm(s.qd[0] - task_part[0])),
                           ("tip_error_m", np.linalg.norm(r.tip_error_m[0])), ("saturated", r.saturated[0].any())):
            self.log[key].append(value)


def run_cycles(model: mujoco.MjModel, *, null_damping: float, cycles: int = 5) -> dict[str, NDArray]:
    """Simulate ``cycles`` periods from q = 0 with the acceleration criterion.

    Returns:
        time_s, q, self_motion, tip_error_m, saturated (per sample, t = 0..cycles P),
        drift_rad (|q(kP) - q(0)| for k = 1..cycles), peak_self_motion (per cycle).
    """
    robot = Robot(model)
    ctl = AccelerationController(robot, null_damping=null_damping)
    per = int(round(PERIOD_S / model.opt.timestep))
    task = PathTask(back_and_forth, timestep_s=model.opt.timestep, duration_s=cycles * PERIOD_S,
                    q0_rad=np.zeros(robot.nv))
    sink = _SelfMotion(ctl)
    Rollout(DataStepper(model, robot), task, ctl, sinks=[sink]).run()
    out = {k: np.array(v) for k, v in sink.log.items()}
    out["drift_rad"] = np.linalg.norm(out["q"][per::per][:cycles] - out["q"][0], axis=1)
    out["peak_self_motion"] = out["self_motion"][:per * cycles].reshape(cycles, per).max(axis=1)
    return out


def main(argv: list[str] | None = None) -> int:
    """Run both variants and save the figure."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/null_space.png"))
    parser.add_argument("--cycles", type=int, default=5)
    args = parser.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from arm4dof.assets import load_model

    model = load_model()
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for kn, label in ((0.0, "eq 63 as printed (k_n = 0)"), (10.0, "null-space damping k_n = 10 /s")):
        out = run_cycles(model, null_damping=kn, cycles=args.cycles)
        ax1.plot(out["time_s"], out["self_motion"], label=label)
        ax2.plot(out["time_s"], np.linalg.norm(out["q"] - out["q"][0], axis=1), label=label)
        print(f"k_n = {kn:4.1f}: peak self-motion per cycle {np.round(out['peak_self_motion'], 4).tolist()}, "
              f"drift {np.round(out['drift_rad'], 4).tolist()} rad, max tip error {out['tip_error_m'].max():.2e} m")
    ax1.set_ylabel("|qd - J_W^PI J qd| [rad/s]")
    ax2.set_ylabel("|q(t) - q(0)| [rad]")
    ax2.set_xlabel("t [s]")
    for t in np.arange(1, args.cycles + 1) * PERIOD_S:
        ax1.axvline(t, color="0.8", lw=0.5)
        ax2.axvline(t, color="0.8", lw=0.5)
    ax1.legend()
    ax1.set_title(f"Acceleration criterion, {args.cycles} back-and-forth cycles of {PERIOD_S} s")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

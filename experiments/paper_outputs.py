"""Files of ``arm4dof paper``: summary.json, joints.csv, the two figures and comparison.md.

Every number written here comes from :class:`arm4dof.experiments.paper.PaperRun`; the
figures and the table read the same arrays, so they cannot disagree. Each file is written
through a temporary file and renamed (:mod:`arm4dof.envs.logs.outputs`): a killed run leaves
the previous version or none, never half a file.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from arm4dof.assets import load_model, model_path
from arm4dof.envs.logs.outputs import AtomicOutput, write_atomic
from arm4dof.experiments import report
from arm4dof.experiments.model_facts import model_facts
from arm4dof.experiments.energy_section import energy_section
from arm4dof.experiments.paper import PaperRun

#: One line style per criterion, so that curves lying on top of each other stay visible.
_STYLES = ("-", "-", "-", "--", "-.")

__all__ = ["CSV_COLUMNS", "VIDEO_CONTROLLERS", "write_summary", "write_joints_csv", "write_figures",
           "write_comparison", "write_video"]

#: The four criteria of section 3, tiled 2 x 2 in paper.mp4.
VIDEO_CONTROLLERS = ("geometric", "velocity", "acceleration", "energy")

CSV_COLUMNS = (["t", "controller"] + [f"q{i}" for i in range(1, 5)] + [f"qd{i}" for i in range(1, 5)]
               + [f"tau{i}" for i in range(1, 5)] + [f"u{i}" for i in range(1, 5)]
               + [f"i{i}" for i in range(1, 5)] + ["x", "y", "z", "xr", "yr", "zr"])


def write_summary(out: Path, runs: list[PaperRun], *, weights: str) -> dict[str, Any]:
    """summary.json: weights, per-controller metrics, the S and W used, and the motor data.

    Each ``controllers.<name>`` entry also holds ``provenance``: that run's record
    (:func:`arm4dof.envs.logs.provenance.provenance`, the same keys as its MCAP metadata).
    """
    facts = model_facts(load_model(), path=model_path())
    summary = {
        "weights": weights,
        "controllers": {r.name: {**r.metrics(), "provenance": r.run.provenance} for r in runs},
        "S_kg_m2": facts["S_model_kg_m2"] if weights == "model" else facts["S_paper_kg_m2"],
        "W_kg_m2": facts["W_model_kg_m2"] if weights == "model" else facts["W_paper_kg_m2"],
        "weights_note": "S and W apply to the velocity and acceleration criteria; geometric and "
                        "energy use W = I, extended_jacobian the synergy q4 = (2/3) q3",
        "motors": facts["motors"],
        "units": {"kinetic_energy_integral": "J s", "criterion_integral": "criterion s",
                  "electrical_energy_j": "J (negative: net regeneration)"},
    }
    write_atomic(out / "summary.json", json.dumps(report.jsonable(summary), indent=2) + "\n")
    return summary


def write_joints_csv(out: Path, runs: list[PaperRun]) -> None:
    """joints.csv: one row per control step per controller, SI units."""
    with AtomicOutput(out / "joints.csv") as tmp, tmp.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(CSV_COLUMNS)
        for r in runs:
            ro = r.run.trace
            block = np.column_stack([ro.time_s, ro.q_rad, ro.qd_rad_s, ro.torque_nm, ro.voltage_v,
                                     ro.current_a, ro.tip_m, ro.ref_m])
            for row in block:
                writer.writerow([f"{row[0]:.6f}", r.name] + [repr(float(v)) for v in row[1:]])


def write_figures(out: Path, runs: list[PaperRun]) -> None:
    """fig6_joints.png (q_i(t), the counterpart of Fig. 6) and tip_path.png (3D paths)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    for j, ax in enumerate(axes.flat):
        for r, style in zip(runs, _STYLES):
            ax.plot(r.run.trace.time_s, r.run.trace.q_rad[:, j], style, label=r.name)
        ax.set_title(f"q{j + 1}(t)")
        ax.set_ylabel("[rad]")
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Joint trajectories of the reach (eqs 90-91), one line per criterion (cf. Fig. 6)")
    fig.tight_layout()
    with AtomicOutput(out / "fig6_joints.png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    _tip_figure(out, runs, plt)


def _tip_figure(out: Path, runs: list[PaperRun], plt) -> None:
    """3D paths (they overlap at this scale) beside the tip error over time, where they do not."""
    fig = plt.figure(figsize=(12, 5.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ref = runs[0].run.trace.ref_m
    ax.plot(*ref.T, "k--", lw=2.5, label="reference (eq 90)")
    for r, style in zip(runs, _STYLES):
        ax.plot(*r.run.trace.tip_m.T, style, lw=1, label=r.name)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title("Tip path")
    err_ax = fig.add_subplot(1, 2, 2)
    for r, style in zip(runs, _STYLES):
        ro = r.run.trace
        err_ax.semilogy(ro.time_s[1:], ro.tip_error_m[1:] * 1e3, style, lw=1.2,
                        label=f"{r.name} (max {r.run.summary['max_tip_error_m'] * 1e3:.3f} mm)")
    err_ax.axhline(1.0, color="grey", lw=0.8, ls=":")
    err_ax.set_xlabel("t [s]")
    err_ax.set_ylabel("|x_ref - x| [mm]")
    err_ax.set_title("Tip error (1 mm dotted)")
    err_ax.grid(alpha=0.3, which="both")
    err_ax.legend(fontsize=7)
    fig.tight_layout()
    with AtomicOutput(out / "tip_path.png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def _table(metrics: dict[str, dict]) -> list[str]:
    head = ("| criterion | weights | max err [mm] | rms err [mm] | electrical energy [J] | "
            "∫E_k dt [J s] | ∫criterion dt | peak \\|τ\\| [N m] | peak \\|u\\| [V] | saturated steps |")
    lines = [head, "|" + "---|" * 10]
    for name, m in metrics.items():
        lines.append(
            f"| {name} | {m['weights']} | {m['max_tip_error_m'] * 1e3:.4f} | {m['rms_tip_error_m'] * 1e3:.4f} | "
            f"{m['electrical_energy_j']:.3f} | {m['kinetic_energy_integral']:.3f} | {m['criterion_integral']:.4g} | "
            f"{' '.join(f'{v:.1f}' for v in m['peak_torque_nm'])} | "
            f"{' '.join(f'{v:.1f}' for v in m['peak_voltage_v'])} | {m['saturated_steps']} |")
    return lines


def _paragraph(metrics: dict[str, dict]) -> str:
    """What differs between the criteria, stated from the numbers in the table."""
    by = lambda key: sorted(metrics, key=lambda n: metrics[n][key])  # noqa: E731
    q = {n: np.asarray(m["q_final_rad"]) for n, m in metrics.items()}
    spread = {n: float(np.abs(v - q[by("max_tip_error_m")[0]]).max()) for n, v in q.items()}
    most_apart = max(spread, key=spread.get)
    v_peak = {n: max(m["peak_voltage_v"]) for n, m in metrics.items()}
    sentences = [
        f"All criteria put the tip on the same path (largest error {max(m['max_tip_error_m'] for m in metrics.values()) * 1e3:.3f} mm), "
        "so they differ only in how they use the arm's one redundant degree of freedom.",
        f"`{by('max_tip_error_m')[0]}` tracks most closely (the energy balance below compares the criteria's "
        "losses; raw electrical energy depends on each criterion's start velocity).",
        f"`{by('kinetic_energy_integral')[0]}` moves with the least kinetic energy over the reach "
        f"(∫E_k dt = {metrics[by('kinetic_energy_integral')[0]]['kinetic_energy_integral']:.3f} J s).",
        f"The final postures differ most for `{most_apart}`, up to {spread[most_apart]:.3f} rad from "
        f"`{by('max_tip_error_m')[0]}`: the energy criterion lets gravity carry the arm through its null space, "
        "the synergy criteria keep the joints' velocities or accelerations small in their S-weighted metric, and the "
        "extended Jacobian holds q4 = (2/3) q3.",
        f"The highest voltage any criterion needs is {max(v_peak.values()):.1f} V (`{max(v_peak, key=v_peak.get)}`), "
        "well inside the ±48 V range.",
    ]
    return " ".join(sentences)


def write_comparison(out: Path, summary: dict[str, Any], study: list[str] | None = None) -> None:
    """comparison.md: the metrics table, one paragraph on what differs between the criteria, their energy
    balance and, when given, the lines of the open/closed-loop study
    (:func:`~arm4dof.experiments.feedback_study.comparison_section`)."""
    metrics = summary["controllers"]
    start_rule = next(iter(metrics.values()))["start_rule"]
    text = "\n".join([
        "# The paper's example (section 4) under each criterion", "",
        f"Reach of eqs 90-91, T = 1 s, MuJoCo at 1 kHz with the DC motors; S of eq 96: `{summary['weights']}`.", "",
        *_table(metrics), "", _paragraph(metrics), "", *energy_section(metrics, start_rule), *(study or []),
    ])
    write_atomic(out / "comparison.md", text)


def write_video(out: Path, runs: list[PaperRun], *, fps: float = 30.0) -> int:
    """paper.mp4: the four criteria side by side (2 x 2), replayed from their logs; returns frames."""
    from arm4dof.envs.render.video import write_grid_video

    chosen = [r for r in runs if r.name in VIDEO_CONTROLLERS]
    return write_grid_video([r.run.trace for r in chosen], out / "paper.mp4", columns=2, fps=fps,
                            labels=[r.name for r in chosen])

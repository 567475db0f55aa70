"""Files of ``arm4dof paper``: summary.json, joints.csv, the two figures, comparison.md and paper.mp4.

Every number written here comes from :class:`arm4dof.experiments.paper.PaperRun`; the
figures and the table read the same arrays, so they cannot disagree. Each file is written
through a temporary file and renamed (:mod:`arm4dof.envs.logs.outputs`): a killed run leaves
the previous version or none, never half a file.
"""

from __future__ import annotations

import csv
import json
from concurrent.futures import Future
from pathlib import Path
from typing import Any, Callable

import mujoco
import numpy as np

from arm4dof.assets import load_model, model_path
from arm4dof.envs.logs.outputs import AtomicOutput, write_atomic
from arm4dof.experiments import report
from arm4dof.experiments.model_facts import model_facts
from arm4dof.experiments.energy_section import energy_section
from arm4dof.experiments.paper import PAPER_CONTROLLERS, PaperRun
from arm4dof.experiments.paper_report import comparison_text, ends_at_t
from arm4dof.experiments.palette import colour, linestyle, rgba

__all__ = ["CSV_COLUMNS", "VIDEO_CONTROLLERS", "comparison_markdown", "write_summary", "summary_with_video",
           "write_joints_csv", "write_figures", "figure_setting", "write_joint_figure", "write_tip_figure",
           "write_comparison", "start_video",
           "video_frames_memory", "video_settings", "write_video"]

#: Every criterion of the paper run, tiled 3 x 2 in paper.mp4.
VIDEO_CONTROLLERS = PAPER_CONTROLLERS
#: paper.mp4's playback speed (0.25: a 1 s reach lasts 4 s) and frame rate [1/s].
VIDEO_SPEED, VIDEO_FPS = 0.25, 24.0
#: Whether paper.mp4's tiles are anti-aliased (multisampled); off, they take about half the render time.
VIDEO_MULTISAMPLE = False
#: paper.mp4's tile columns and tile size (width, height) [px].
VIDEO_COLUMNS, VIDEO_TILE_PX = 3, (320, 240)
#: Chunks of paper.mp4's frames in flight between the workers and this process (:func:`video_frames_memory`).
VIDEO_SLOTS = 8

#: joints.csv's header: each column's unit is in its name (rad, rad/s, N m, V, A, m).
CSV_COLUMNS = (["t_s", "controller"] + [f"q{i}_rad" for i in range(1, 5)] + [f"qd{i}_rad_s" for i in range(1, 5)]
               + [f"tau{i}_nm" for i in range(1, 5)] + [f"u{i}_v" for i in range(1, 5)]
               + [f"i{i}_a" for i in range(1, 5)] + ["x_m", "y_m", "z_m", "x_ref_m", "y_ref_m", "z_ref_m"])


def write_summary(out: Path, runs: list[PaperRun], *, weights: str, check: dict | None = None,
                  study: dict | None = None, video: dict | None = None,
                  files: list[str] | None = None) -> dict[str, Any]:
    """summary.json: weights, the run's setting, per-controller metrics and options, the S and W
    used, the motor data, ``paper_check`` (:func:`~arm4dof.experiments.paper.paper_check`),
    ``feedback_study`` (the open/closed-loop runs' summaries, ``wall_s`` elapsed and ``runs_wall_s_sum``, the
    runs' own wall times summed [s]; or None) and ``video``
    (paper.mp4's settings, :func:`video_settings`, once paper.mp4 is closed; None before, or when no
    video is written) and ``files``: the names of the files in ``out`` that this run has written so far
    (``arm4dof paper`` rewrites it once every output is written; a file beside summary.json that it does
    not list is not of this run; None when not given).

    Each ``controllers.<name>`` entry also holds ``provenance``: that run's record
    (:func:`arm4dof.envs.logs.provenance.provenance`, the same keys as its MCAP metadata).
    """
    model = load_model()
    facts = model_facts(model, path=model_path())
    first = runs[0].run.provenance
    summary = {
        "weights": weights,
        "run": {"duration_s": runs[0].run.summary["duration_s"], "horizon_s": first["horizon_s"],
                "timestep_s": first["timestep_s"],
                "integrator": mujoco.mjtIntegrator(model.opt.integrator).name, "start_rule": first["start_rule"]},
        "paper_check": check,
        "feedback_study": study,
        "video": video,
        "files": files,
        "controllers": {r.name: {**r.metrics(), "provenance": r.run.provenance} for r in runs},
        "S_kg_m2": facts["S_model_kg_m2"] if weights == "model" else facts["S_paper_kg_m2"],
        "W_kg_m2": facts["W_model_kg_m2"] if weights == "model" else facts["W_paper_kg_m2"],
        "weights_note": "S and W apply to the velocity and acceleration criteria; each controller's "
                        "options (W, w, gains, kappa, ...) are in controllers.<name>.options",
        "motors": facts["motors"],
        "units": {"kinetic_energy_integral": "J s", "criterion_integral": "criterion s",
                  "electrical_energy_j": "J (negative: net regeneration)"},
    }
    return summary_with_video(out, summary, video)


def summary_with_video(out: Path, summary: dict[str, Any], video: dict | None, *,
                       files: list[str] | None = None) -> dict[str, Any]:
    """Write summary.json as ``summary`` (of :func:`write_summary`) with ``video`` (and ``files``, if given) in
    its place; return it. Once paper.mp4 is closed this names it without computing the rest again."""
    summary = {**summary, "video": video, **({} if files is None else {"files": files})}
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
            writer.writerows([f"{row[0]:.6f}", r.name, *map(repr, row[1:])] for row in block.tolist())


def write_figures(out: Path, runs: list[PaperRun], *, submit: Callable[..., Future] | None = None) -> list[Future]:
    """fig6_joints.png (:func:`write_joint_figure`) and tip_path.png (:func:`write_tip_figure`); with
    ``submit`` (a :class:`~arm4dof.experiments.paper_pool.PaperPool`'s, say) both are drawn by one
    worker (matplotlib's import and first draw, about a second of CPU, are then paid once) and the
    job's future is returned, else both are written before this returns ([])."""
    if submit is not None:
        return [submit(write_figures, out, runs)]
    write_joint_figure(out, runs)
    write_tip_figure(out, runs)
    return []


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figure_setting(runs: list[PaperRun]) -> str:
    """The options that shaped the runs a figure draws, for its title: S of eq 96 (the synergy criteria's), the
    start rule, h, T and the span drawn, each from the runs' provenance (several values joined by '/')."""
    def values(key: str, scale: float | None = None) -> str:
        got = (r.run.provenance["controller_options"].get(key) if key == "weights" else r.run.provenance[key]
               for r in runs)
        return "/".join(dict.fromkeys(f"{v * scale:g}" if scale else str(v) for v in got if v is not None)) or "-"

    return (f"S of eq 96 = {values('weights')} (velocity, acceleration), start {values('start')}, "
            f"h = {values('timestep_s', 1e3)} ms, T = {values('duration_s', 1.0)} s, "
            f"t = 0 to {values('horizon_s', 1.0)} s")


def _reference_name(runs: list[PaperRun]) -> str:
    """The reference the runs follow: eq 90, or eq 90 blended to rest (``--start rest``)."""
    return "eq 90 blended to rest" if all(r.run.provenance["start"] == "rest" for r in runs) else "eq 90"


def write_joint_figure(out: Path, runs: list[PaperRun]) -> None:
    """fig6_joints.png: q_i(t), the counterpart of Fig. 6, over each criterion's difference from the
    velocity criterion, where the curves overlap."""
    plt = _pyplot()
    base = next((r for r in runs if r.name == "velocity"), runs[0])
    fig, axes = plt.subplots(2, 4, figsize=(16, 7), sharex=True, layout="constrained")  # margins from the labels
    for j in range(axes.shape[1]):
        for r in runs:
            t, q = r.run.trace.time_s, r.run.trace.q_rad[:, j]
            style = {"color": colour(r.name), "linestyle": linestyle(r.name), "lw": 1.4, "label": r.name}
            axes[0, j].plot(t, q, **style)
            axes[1, j].plot(t, q - base.run.trace.q_rad[:, j], **style)
        axes[0, j].set_ylabel(f"q{j + 1} [rad]")
        axes[1, j].set_ylabel(f"q{j + 1} − q{j + 1} of {base.name} [rad]")
        axes[1, j].set_xlabel("t [s]")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    reach = "eqs 90-91" if _reference_name(runs) == "eq 90" else f"{_reference_name(runs)} (eq 91's timing)"
    fig.suptitle(f"Joint angles along the reach of {reach}, one colour per criterion (Fig. 6 shows velocity only)\n"
                 + figure_setting(runs))
    with AtomicOutput(out / "fig6_joints.png") as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def write_tip_figure(out: Path, runs: list[PaperRun]) -> None:
    """tip_path.png: 3D paths (they overlap at this scale) beside the tip error over time, where they do not."""
    plt = _pyplot()
    fig = plt.figure(figsize=(12, 5.5), layout="constrained")  # margins from the labels drawn
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ref = runs[0].run.trace.ref_m
    ax.plot(*ref.T, "k--", lw=2.5, label=f"reference ({_reference_name(runs)})")
    for r in runs:
        ax.plot(*r.run.trace.tip_m.T, color=colour(r.name), linestyle=linestyle(r.name), lw=1, label=r.name)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title("Tip path [m]")
    err_ax = fig.add_subplot(1, 2, 2)
    for r in runs:
        ro = r.run.trace
        err_ax.semilogy(ro.time_s[1:], ro.tip_error_m[1:] * 1e3, color=colour(r.name), linestyle=linestyle(r.name),
                        lw=1.2,
                        label=f"{r.name} (max {r.run.summary['max_tip_error_m'] * 1e3:.3f} mm)")
    err_ax.axhline(1.0, color="grey", lw=0.8, ls=":")
    err_ax.set_xlabel("t [s]")
    err_ax.set_ylabel("|x_ref - x| [mm]")
    err_ax.set_title("Tip error (1 mm dotted)")
    err_ax.grid(alpha=0.3, which="both")
    err_ax.legend(fontsize=7)
    fig.suptitle(figure_setting(runs), fontsize=10)
    with AtomicOutput(out / "tip_path.png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def write_comparison(out: Path, summary: dict[str, Any]) -> None:
    """comparison.md (:func:`~arm4dof.experiments.paper_report.comparison_text`), with the criteria's
    energy balance (:func:`~arm4dof.experiments.energy_section.energy_section`) and, when given, the
    lines of the open/closed-loop study (:func:`~arm4dof.experiments.feedback_study.comparison_section`) and,
    when ``out`` holds an ``optimal.json`` of ``arm4dof optimal``, its section."""
    from arm4dof.experiments.optimal.report import read_optimal

    write_atomic(out / "comparison.md", comparison_markdown(summary, optimal=read_optimal(out)))


def comparison_markdown(summary: dict[str, Any], optimal: dict[str, Any] | None = None) -> str:
    """The text of comparison.md (see :func:`write_comparison`), from ``summary`` (and ``optimal``) alone."""
    from arm4dof.experiments.feedback_study import comparison_section
    from arm4dof.experiments.optimal.report import optimal_section

    metrics, study = summary["controllers"], summary.get("feedback_study")
    start_rule = next(iter(metrics.values()))["start_rule"]
    lines = comparison_section(study["rows"], study["wall_s"]) if study else []
    extra = optimal_section(optimal, summary) if optimal else []
    run = summary["run"]
    until = "T" if ends_at_t(run) else f"the run's last sample, t = {run['horizon_s']:g} s"
    return comparison_text(summary, [*energy_section(metrics, start_rule, until), *lines, *extra])


def start_video(runs: list[PaperRun], *, submit: Callable[..., Future] | None = None, fps: float = VIDEO_FPS,
                speed: float = VIDEO_SPEED, shared=None):
    """paper.mp4's frames (:class:`~arm4dof.envs.render.grid.GridJobs`): every criterion side by side
    (:data:`VIDEO_COLUMNS` columns of :data:`VIDEO_TILE_PX` tiles), at ``speed`` with a clock, each tip
    trace in its criterion's colour, without shadows (a fifth of the render time) and, unless
    :data:`VIDEO_MULTISAMPLE`, without anti-aliasing; drawn in ``submit``'s workers from now on (handed
    back through ``shared``, a :func:`video_frames_memory` made before they were forked, if given), or
    later here."""
    from arm4dof.envs.render.grid import GridJobs, grid_plan

    chosen = [r for r in runs if r.name in VIDEO_CONTROLLERS]
    plan = grid_plan([r.run.trace for r in chosen], columns=VIDEO_COLUMNS, fps=fps, speed=speed, clock=True,
                     labels=[r.name for r in chosen], trace_rgbas=[rgba(r.name) for r in chosen], shadows=False,
                     multisample=VIDEO_MULTISAMPLE, tile_width=VIDEO_TILE_PX[0], tile_height=VIDEO_TILE_PX[1])
    return GridJobs(plan, submit, shared)


def video_frames_memory():
    """Shared memory for paper.mp4's frames drawn in forked workers
    (:class:`~arm4dof.envs.render.shared_frames.SharedFrames`): :data:`VIDEO_SLOTS` chunks of
    :data:`~arm4dof.envs.render.grid.GRID_CHUNK_FRAMES` frames of every criterion's tile; make it
    before the workers are forked, close it after they end."""
    from arm4dof.envs.render.grid import GRID_CHUNK_FRAMES
    from arm4dof.envs.render.shared_frames import SharedFrames

    rows = -(-len(VIDEO_CONTROLLERS) // VIDEO_COLUMNS)
    frame_bytes = VIDEO_COLUMNS * VIDEO_TILE_PX[0] * rows * VIDEO_TILE_PX[1] * 3
    return SharedFrames(GRID_CHUNK_FRAMES * frame_bytes, VIDEO_SLOTS)


def video_settings(jobs) -> dict[str, Any]:
    """What shaped paper.mp4 (``jobs`` from :func:`start_video`): its frame and tile sizes, the tiles'
    order and trace colours (RGBA), frame rate, playback speed, frame count, the clock and the render settings."""
    from arm4dof.envs.render.encoder import ENCODER_SETTINGS
    from arm4dof.envs.render.polyline import POLYLINE_TOLERANCE_PX

    plan = jobs.plan
    width, height = plan.size
    return {"width_px": width, "height_px": height, "fps": plan.fps, "speed": plan.speed, "frames": plan.n_frames,
            "tiles": {"columns": plan.cols, "rows": plan.rows, "width_px": plan.tile_width,
                      "height_px": plan.tile_height, "order": list(plan.labels),
                      "trace_rgba": [None if c is None else [round(float(x), 6) for x in c] for c in plan.colours]},
            "clock": plan.clock, "camera": plan.camera, "shadows": plan.shadows, "reflections": plan.shadows,
            "multisample": plan.multisample, "encoder": dict(ENCODER_SETTINGS),
            "polyline_tolerance_px": POLYLINE_TOLERANCE_PX}


def write_video(out: Path, runs: list[PaperRun], *, jobs=None, **options: Any) -> int:
    """Write paper.mp4 (:func:`start_video` of ``runs`` and ``options``, or its ``jobs`` started
    already); returns the frame count."""
    from arm4dof.envs.logs.outputs import check_outputs

    check_outputs({"the video": out / "paper.mp4"}, {})
    return (jobs or start_video(runs, **options)).write(out / "paper.mp4")

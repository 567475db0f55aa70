"""The 7-DOF study's outputs: its tables and sentences, one figure per reach; each file written atomically.

Every number in the tables, every sentence and every curve comes from the runs of
:mod:`arm4dof.experiments.arm7_study` (its ``Arm7Run`` objects and ``study_summary``); the sentences
are formed from the numbers, not fixed text.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from arm4dof.envs.logs.outputs import AtomicOutput, write_atomic
from arm4dof.experiments.arm7_study import REACHES
from arm4dof.experiments.palette import colour, linestyle

__all__ = ["JSON_NAME", "MARKDOWN_NAME", "figure_name", "markdown", "write_outputs", "write_figure"]

#: Files of ``--out`` (and one figure per reach, :func:`figure_name`).
JSON_NAME, MARKDOWN_NAME = "arm7_study.json", "arm7_study.md"
#: The variants the figure draws: without any limit handling (faint) and with both (solid).
FIGURE_VARIANTS = ("none", "both")


def figure_name(reach: str) -> str:
    """The figure of reach ``reach``."""
    return f"arm7_{reach}.png"


def markdown(s: dict[str, Any]) -> str:
    """Per reach, the table of every run, the least margins side by side and the sentences drawn from them."""
    lines = [f"# Criteria on the Franka Emika Panda ({s['model_file']}, site {s['site']})", "",
             "Limit handling: " + "; ".join(f"{k} = {_variant_text(v)}" for k, v in s["variants"].items())
             + f" (default: {s['limit_gain_scale']:g} x each criterion's own limit_gain: 1/s for the "
             "velocity-level criteria, 1/s^2 for the others).", ""]
    for reach, spec in s["reaches"].items():
        rows = [r for r in s["rows"] if r["reach"] == reach]
        lines += [f"## Reach {reach!r}", "",
                  f"{spec['distance_m']} m along {np.round(spec['direction'], 4).tolist()} from {spec['start']} in "
                  f"T = {spec['duration_s']} s (eq 91's alpha, bump {spec['bump_m']}), simulated for "
                  f"{spec['horizon_s']:g} s.", "", *_run_table(rows), "", *_margin_table(rows, s["variants"]), "",
                  *_sentences(rows), ""]
    return "\n".join(lines)


def _variant_text(v: dict[str, Any]) -> str:
    gain = "default" if v["limit_gain"] is None else f"{v['limit_gain']:g}"
    return f"limit_gain {gain}, clamp {'on' if v['limit_clamp'] else 'off'}"


def _fmt(value: float | None, spec: str, scale: float = 1.0) -> str:
    """``value * scale`` formatted, or "diverged" for the None a diverged run's metric becomes in JSON."""
    return "diverged" if value is None else format(value * scale, spec)


def _run_table(rows: list[dict[str, Any]]) -> list[str]:
    out = ["| criterion | limits | limit_gain | max tip error [mm] | min margin [rad] (joint) | clamped steps "
           "| saturated steps | peak abs(qd)/qd_max (joint) |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['controller']} | {r['variant']} | {r['limit_gain']:g} | "
                   f"{_fmt(r['max_tip_error_m'], '.4g', 1e3)} | "
                   f"{_fmt(r['min_margin_rad'], '+.4f')} ({r['min_margin_joint']}) | {r['clamped_steps']} | "
                   f"{r['saturated_steps']} | {_fmt(r['peak_speed_over_limit'], '.2f')} ({r['peak_speed_joint']}) |")
    return out


def _margin_table(rows: list[dict[str, Any]], variants: dict[str, Any]) -> list[str]:
    out = ["| criterion | " + " | ".join(f"min margin, {v} [rad]" for v in variants) + " |",
           "|---|" + "---|" * len(variants)]
    for name in dict.fromkeys(r["controller"] for r in rows):
        by = {r["variant"]: r for r in rows if r["controller"] == name}
        cells = [_fmt(by[v]["min_margin_rad"], "+.4f") if v in by else "-" for v in variants]
        out.append(f"| {name} | " + " | ".join(cells) + " |")
    return out


def _sentences(rows: list[dict[str, Any]]) -> list[str]:
    """What the rows of one reach say: who leaves a range in each variant, and what the barrier changes;
    a run that diverged is named and left out of the rest."""
    diverged = [f"{r['controller']} ({r['variant']})" for r in rows if r["diverged"]]
    out = [f"Diverged, left out below: {', '.join(diverged)}."] if diverged else []
    rows = [r for r in rows if not r["diverged"]]
    for variant in dict.fromkeys(r["variant"] for r in rows):
        some = [r for r in rows if r["variant"] == variant]
        past = [f"{r['controller']} ({-r['min_margin_rad']:.4f} rad past {r['min_margin_joint']}'s limit)"
                for r in some if r["min_margin_rad"] < 0]
        worst = max(some, key=lambda r: r["max_tip_error_m"])
        verb = " leaves a range" if len(past) == 1 else " leave a range"
        out.append(f"With limits {variant!r}: " + (", ".join(past) + verb if past else
                                                   "every criterion stays inside every range")
                   + f"; the largest tip error is {worst['controller']}'s, {worst['max_tip_error_m'] * 1e3:.4g} mm.")
    pairs = [(a, b) for a in rows if a["variant"] == "none" for b in rows
             if b["variant"] == "both" and b["controller"] == a["controller"]]
    changed = [f"{a['controller']} {a['min_margin_rad']:+.4f} -> {b['min_margin_rad']:+.4f} rad "
               f"(tip error {a['max_tip_error_m'] * 1e3:.4g} -> {b['max_tip_error_m'] * 1e3:.4g} mm)"
               for a, b in pairs if abs(b["min_margin_rad"] - a["min_margin_rad"]) > 1e-4]
    same = [b for a, b in pairs if abs(b["min_margin_rad"] - a["min_margin_rad"]) <= 1e-4]
    if changed:
        out.append("Barrier and clamp against neither, least margin: " + "; ".join(changed) + ".")
    apart = [b["controller"] for b in same if not b.get("barrier_margin_joints")]
    near = [f"{b['controller']} ({', '.join(b['barrier_margin_joints'])})"
            for b in same if b.get("barrier_margin_joints")]
    if apart:
        out.append(f"Unchanged within 1e-4 rad, no joint came within the barrier's margin: {', '.join(apart)}.")
    if near:
        out.append("Unchanged within 1e-4 rad, though a joint came within the barrier's margin, so it acted, but moved "
                   f"the least margin by less: {', '.join(near)}.")
    return out


def write_outputs(out: Path, runs: Sequence[Any], s: dict[str, Any]) -> list[Path]:
    """``out``/arm7_study.json, arm7_study.md and one figure per reach, each through a temporary file;
    returns the paths written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / JSON_NAME, json.dumps(s, indent=2) + "\n")
    write_atomic(out / MARKDOWN_NAME, markdown(s))
    written = [out / JSON_NAME, out / MARKDOWN_NAME]
    for reach in s["reaches"]:
        chosen = [r for r in runs if r.reach == reach and r.variant in FIGURE_VARIANTS]
        if chosen:
            write_figure(out / figure_name(reach), chosen, reach)
            written.append(out / figure_name(reach))
    for reach in REACHES:  # an earlier study's figure of a reach this one left out does not describe it
        if out / figure_name(reach) not in written:
            (out / figure_name(reach)).unlink(missing_ok=True)
    return written


def write_figure(path: Path, runs: Sequence[Any], reach: str) -> None:
    """q_i(t) of every criterion, shaded beyond each range, and the tip error: with both limit measures
    solid, without any faint."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 4, figsize=(17, 7.5), sharex=True)
    low, high = runs[0].limits.low_rad, runs[0].limits.high_rad
    for j, ax in enumerate(axes.flat[:7]):
        for r in runs:
            ax.plot(r.trace.time_s, r.trace.q_rad[:, j], **_style(r))
        ax.set_ylim(*_joint_view(np.concatenate([r.trace.q_rad[:, j] for r in runs]), low[j], high[j]))
        ax.axhspan(low[j] - 10, low[j], color="grey", alpha=0.3, lw=0)
        ax.axhspan(high[j], high[j] + 10, color="grey", alpha=0.3, lw=0)
        ax.set_ylabel(f"q{j + 1} [rad]")
        ax.grid(alpha=0.3)
    err = axes.flat[7]
    for r in runs:
        err.semilogy(r.trace.time_s[1:], np.maximum(r.trace.tip_error_m[1:], 1e-9) * 1e3, **_style(r))
    err.set_ylabel("|x_ref - x| [mm]")
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    err.grid(alpha=0.3, which="both")
    err.legend(fontsize=6, loc="lower right", ncol=2)
    fig.suptitle(f"Franka Emika Panda, reach {reach!r}: joint angles (grey: beyond the range) and tip error per "
                 "criterion; solid: barrier and clamp, faint: neither")
    fig.tight_layout()
    with AtomicOutput(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def _joint_view(q: np.ndarray, low: float, high: float, near_rad: float = 0.3) -> tuple[float, float]:
    """The y range of a joint's panel [rad]: its angles, padded, stretched to a limit within ``near_rad``."""
    q_min, q_max = float(q.min()), float(q.max())
    pad = 0.08 * (q_max - q_min) + 0.05
    bottom = min(q_min - pad, low - 0.05) if q_min - low < near_rad else q_min - pad
    top = max(q_max + pad, high + 0.05) if high - q_max < near_rad else q_max + pad
    return bottom, top


def _style(run: Any) -> dict[str, Any]:
    faint = run.variant != "both"
    return {"color": colour(run.name), "linestyle": linestyle(run.name), "lw": 0.8 if faint else 1.5,
            "alpha": 0.4 if faint else 1.0, "label": f"{run.name} ({run.variant})"}

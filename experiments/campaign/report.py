"""The campaign report: ``summary.md`` and PNG plots (matplotlib, Agg) from the dataset.

- ``error_vs_energy.png``: RMS tip error against the energy lost (copper + friction, from the
  row's ``energy_balance``: raw electrical energy depends on the start's kinetic energy), one series per
  controller (and weights, when several were swept);
- ``error_by_parameter.png``: median RMS tip error against each swept numeric
  parameter (duration, motor scale, noise, gains), one line per controller.

It reads the dataset's flat columns (``end_m_1``, ``gain_kx``, ...; see
:mod:`~arm4dof.experiments.campaign.dataset`). Every sentence of ``summary.md`` is
computed from the rows: counts, what was swept, and which series is lowest or highest.
Runs whose ``status`` is ``"failed"`` are counted per series and listed, each with its
``error``, in a section of their own; the statistics and plots are of the runs that finished.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from .report_plots import figure_class, load_plotting, plot_error_by_parameter, plot_error_vs_energy
from .report_rows import (failed_runs, finished_runs, gains, losses_j, option_setting, series_label, swept_parameters,
                          task_key, vector, vector_width)
from .dataset_rows import numeric_options
from .spec_values import CONTROLLER_NAMES

__all__ = ["write_report", "load_plotting", "swept_parameters"]


def _swept_gains(row: dict[str, Any], swept: dict[str, int]) -> str:
    """The gains swept for the row's controller or set away from its defaults, as ``kx=25, kv=60``, or
    ``defaults``."""
    default = numeric_options(row["controller"])
    text = ", ".join(f"{g}={v:g}" for g, v in gains(row).items()
                     if f"{row['controller']}.{g}" in swept or v != default.get(g))
    return text or "defaults"


def _swept_others(row: dict[str, Any], swept: dict[str, int]) -> str:
    """The row's values of the parameters the table has no column for: w where set (null is ones), start, end and
    seed where swept; or ``-``."""
    parts = [f"{key}=(" + ", ".join(f"{x:g}" for x in v) + ")" for key in ("w", "start_m", "end_m")
             if (key in swept or key == "w") and (v := vector(row, key)) is not None]
    return ", ".join(parts + ([f"seed={row['seed']}"] if "seed" in swept else [])) or "-"


def _cell(text: str | None) -> str:
    """Text as one Markdown table cell: one line, pipes escaped."""
    return " ".join(str(text or "").split()).replace("|", "\\|")


def _failed_section(rows: list[dict[str, Any]]) -> list[str]:
    """The section that lists every failed run with its error (none without failed runs)."""
    failed = failed_runs(rows)
    if not failed:
        return []
    lines = ["## Failed runs", "", f"{len(failed)} runs raised an error and have no metrics.", "",
             "| controller | run_id | error |", "|---|---|---|"]
    return lines + [f"| {r['controller']} | {r['run_id']} | {_cell(r.get('error'))} |" for r in failed] + [""]


def _table(rows: list[dict[str, Any]], by_weights: bool) -> list[str]:
    """Markdown rows of the per-series statistics."""
    series: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        series[series_label(r, by_weights)].append(r)
    lines = ["| controller | runs | failed | diverged | rms error median [mm] | max error worst [mm] | "
             "losses median [J] | losses range [J] | electrical median [J] | peak abs(u) max [V] | runs saturating |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for label, group in series.items():
        ok, failed = finished_runs(group), len(failed_runs(group))
        rms = np.array([r["rms_tip_error_m"] for r in ok]) * 1e3
        worst = np.array([r["max_tip_error_m"] for r in ok]) * 1e3
        lost = np.array([losses_j(r) for r in ok])
        electrical = np.array([r["electrical_energy_j"] for r in ok])
        width = vector_width(ok[0], "peak_voltage_v") if ok else 0
        u = max((max(vector(r, "peak_voltage_v", width)) for r in ok), default=float("nan"))
        sat = sum((r["saturated_steps"] or 0) > 0 for r in group)
        stats = (f"{np.median(rms):.4g} | {worst.max():.4g} | {np.median(lost):.4g} | "
                 f"{lost.min():.4g} .. {lost.max():.4g} | {np.median(electrical):.4g} | {u:.3g}") if ok \
            else "— | — | — | — | — | —"
        lines.append(f"| {label} | {len(group)} | {failed} | {len(group) - len(ok) - failed} | {stats} | {sat} |")
    return lines


def _findings(rows: list[dict[str, Any]], by_weights: bool) -> str:
    """Sentences on the runs that finished and on the series' medians, computed from the rows."""
    ok, failed = finished_runs(rows), len(failed_runs(rows))
    bad = len(rows) - len(ok) - failed
    text = [f"{failed} of {len(rows)} runs failed (listed below)." if failed else ""]
    text.append(f"{bad} of {len(rows)} runs diverged or ended with a non-finite error." if bad
                else f"All {len(rows) - failed} runs {'that finished ' if failed else ''}ended with a finite error.")
    series: dict[str, list[dict]] = defaultdict(list)
    for r in ok:
        series[series_label(r, by_weights)].append(r)
    rms = {k: float(np.median([r["rms_tip_error_m"] for r in g])) * 1e3 for k, g in series.items()}
    energy = {k: float(np.median([losses_j(r) for r in g])) for k, g in series.items()}
    if len(series) == 1:
        (label,) = series
        text.append(f"`{label}`: median RMS tip error {rms[label]:.4g} mm, median losses {energy[label]:.4g} J.")
    elif series:
        text.append(f"The median RMS tip error {_extremes(rms, 'mm')}; the median energy lost (copper + friction) "
                    f"{_extremes(energy, 'J')}.")
        text += _unlike(series)
    return " ".join(t for t in text if t)


def _extremes(medians: dict[str, float], unit: str) -> str:
    """'is lowest for `a` (x unit) and highest for `b` (y unit)', or, when the extremes print alike (4
    significant digits), 'is the same for every series (x unit)'."""
    lo, hi = min(medians, key=medians.get), max(medians, key=medians.get)
    low, high = f"{medians[lo]:.4g}", f"{medians[hi]:.4g}"
    if low == high:
        return f"is the same for every series ({low} {unit})"
    return f"is lowest for `{lo}` ({low} {unit}) and highest for `{hi}` ({high} {unit})"


def _unlike(series: dict[str, list[dict[str, Any]]]) -> list[str]:
    """Sentences on how the series' medians are not like for like, from the rows: series that ran different
    tasks (:func:`task_key`), that pool different numbers of option settings, or whose drives saturated (their
    losses then leave out what the current limit dissipates)."""
    out = []
    tasks = {k: {task_key(r) for r in g} for k, g in series.items()}
    if len({frozenset(t) for t in tasks.values()}) > 1:
        common = set.intersection(*tasks.values())
        out.append("Not like for like: the series ran different tasks (reach, motor scale, start noise and its seed): "
                   + ", ".join(f"`{k}` {len(t)}" for k, t in tasks.items()) + f", {len(common)} common to all.")
    settings = {k: len({option_setting(r) for r in g}) for k, g in series.items()}
    if len(set(settings.values())) > 1:
        out.append("The medians pool different numbers of controller option settings (gains, w): "
                   + ", ".join(f"`{k}` {n}" for k, n in settings.items()) + ".")
    saturated = {k: sum((r["saturated_steps"] or 0) > 0 for r in g) for k, g in series.items()}
    if any(saturated.values()):
        out.append("Runs whose drives saturated, whose losses leave out what a current-limited drive dissipates "
                   "(their residual holds it): " + ", ".join(f"`{k}` {n} of {len(series[k])}"
                                                             for k, n in saturated.items() if n) + ".")
    return out


def _sites(rows: list[dict[str, Any]]) -> str:
    """The task sites the runs tracked (each distinct one): a row's ``site``, or where it is null the default its
    model gives (:func:`~arm4dof.assets.build.task_site`: H, else the model's only site)."""
    from arm4dof.assets import load_model
    from arm4dof.assets.build import task_site

    def default(model_file: str | None) -> str:
        try:
            return task_site(load_model(model_file))
        except Exception:  # noqa: BLE001 - a model gone or broken since the runs: name the rule, not a guess
            return "the model's default (H, else its only site)"

    files = {r.get("model_file") for r in rows if r.get("site") is None}
    defaults = {f: default(f) for f in files}
    return ", ".join(sorted({r["site"] if r.get("site") is not None else defaults[r.get("model_file")]
                             for r in rows}))


def _model_line(rows: list[dict[str, Any]]) -> str:
    """The model, site and joint-limit options the runs used (each distinct value), from the rows."""
    def values(key: str, default: str = "-") -> str:
        seen = sorted({str(r.get(key) if r.get(key) is not None else default) for r in rows})
        return ", ".join(seen)

    s = ", ".join(sorted({r["weights"] for r in rows if r.get("weights")})) or "none (no synergy criterion)"
    line = (f"Model: {values('model_file', 'the shipped arm')}; motors {values('attach_motors', 'as in the model')}; "
            f"S of eq 96 (weights) {s}; site {_sites(rows)}; joint limits "
            f"{values('joint_limits', 'model')}; limit_gain {values('gain_limit_gain')}, limit_margin "
            f"{values('gain_limit_margin')}")
    for key, name in (("start_m", "start"), ("end_m", "end")):  # one point for every run: named here (a swept one
        points = {vector(r, key) for r in rows} - {None}             # is in the header and the best runs' rows)
        if len(points) == 1:
            line += f"; reach {name} (" + ", ".join(f"{x:g}" for x in next(iter(points))) + ") m"
    past = sum(1 for r in rows if (r.get("limit_violated_steps") or 0) > 0)
    return line + (f"; {past} runs left a joint range (`limit_violated_steps` > 0)" if past else "")


def _summary(rows: list[dict[str, Any]], name: str, plots: list[Path], by_weights: bool, swept: dict[str, int]) -> str:
    requested = sum(r["mcap"] for r in rows)
    logged = sum(r["mcap_file"] is not None for r in rows)
    best = {}
    for r in finished_runs(rows):
        label = series_label(r, by_weights)
        if label not in best or r["rms_tip_error_m"] < best[label]["rms_tip_error_m"]:
            best[label] = r
    lines = [f"# Campaign {name}", "",
             f"{len(rows)} runs; swept: " + (", ".join(f"{k} ({n} values)" for k, n in swept.items()) or "nothing"),
             "", _model_line(rows), "", f"MCAP: {requested} runs marked, {logged} logged (the `mcap_file` column names each log)",
             "", *_table(rows, by_weights), "", _findings(rows, by_weights), "",
             "## Lowest RMS tip error per controller", "",
             "| controller | run_id | rms error [mm] | losses [J] | duration [s] | motor scale | noise [rad] | gains "
             "| other options |", "|---|---|---|---|---|---|---|---|---|"]
    for label, r in best.items():
        lines.append(f"| {label} | {r['run_id']} | {r['rms_tip_error_m'] * 1e3:.4g} | "
                     f"{losses_j(r):.4g} | {r['duration_s']:g} | {r['motor_scale']:g} | "
                     f"{r['noise_rad']:g} | {_swept_gains(r, swept)} | {_swept_others(r, swept)} |")
    lines += ["", *_failed_section(rows), "Plots: " + ", ".join(f"[{p.name}]({p.name})" for p in plots), ""]
    return "\n".join(lines)


def write_report(table: pa.Table, out_dir: str | Path, *, name: str) -> list[Path]:
    """Write ``summary.md`` and the plots into ``out_dir``; return the files written."""
    figure = figure_class()
    out = Path(out_dir)
    order = {name: i for i, name in enumerate(CONTROLLER_NAMES)}
    rows = sorted(table.to_pylist(), key=lambda r: (order.get(r["controller"], 99), r["weights"] or "", r["run_id"]))
    by_weights = len({r["weights"] for r in rows if r["weights"]}) > 1
    swept = swept_parameters(rows)
    plots = []
    if figure is not None and finished_runs(rows):
        plots.append(plot_error_vs_energy(figure, rows, out / "error_vs_energy.png", name=name, by_weights=by_weights))
        extra = plot_error_by_parameter(figure, rows, out / "error_by_parameter.png", by_weights=by_weights,
                                        swept=swept)
        plots += [extra] if extra else []
    summary = out / "summary.md"
    summary.write_text(_summary(rows, name, plots, by_weights, swept), encoding="utf-8")
    return [summary, *plots]

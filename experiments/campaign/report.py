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

import threading
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from .dataset import GAIN_OPTIONS, VECTORS
from arm4dof.experiments.energy_section import losses_j as _row_losses
from arm4dof.experiments.palette import colour

from .outcome import status_of
from .spec_values import CONTROLLER_NAMES

__all__ = ["write_report", "load_plotting", "swept_parameters"]

_SCALARS = ("duration_s", "motor_scale", "noise_rad")
_VECTORS = ("w", "start_m", "end_m")


_MARKERS = {None: "o", "model": "o", "paper": "s"}


def _style(label: str) -> dict[str, str]:
    """One colour per controller, one marker per weights, the same in every plot."""
    name, _, weights = label.partition(" (")
    return {"color": colour(name), "marker": _MARKERS.get(weights.rstrip(")") or None, "D")}


#: Suffix of a parameter's name -> its unit on an axis.
_UNITS = {"_s": "s", "_rad": "rad", "_m": "m", "_v": "V", "_a": "A", "_nm": "N m", "_hz": "Hz"}


def _axis_label(param: str) -> str:
    """``duration_s`` -> ``duration [s]``; a gain (``...kx``) its unit; a factor ``[1]``."""
    for suffix, unit in _UNITS.items():
        if param.endswith(suffix):
            return f"{param[: -len(suffix)].replace('_', ' ')} [{unit}]"
    units = {"kx": "1/s", "kp": "1/s^2", "kd": "1/s", "kq": "1/s^2", "kv": "1/s", "kf": "1/s",
             "regularisation": "kg m^2", "null_damping": "1/s", "motor_scale": "1"}
    unit = units.get(param.rpartition(".")[2])
    return param.replace("_", " ") + (f" [{unit}]" if unit else "")


def _log_axis(ax) -> None:
    """A log y axis labelled with plain numbers (0.5, 2, 10), minor ticks only over short ranges."""
    from matplotlib import ticker

    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    def minor(v: float, _: int) -> str:
        lo, hi = ax.get_ylim()
        mantissa = round(v / 10 ** np.floor(np.log10(v)), 6)
        return f"{v:g}" if np.log10(hi / lo) <= 2 and mantissa in (2, 3, 5) else ""

    ax.yaxis.set_minor_formatter(ticker.FuncFormatter(minor))
    ax.grid(True, which="both", alpha=0.3)


def _series_label(row: dict[str, Any], by_weights: bool) -> str:
    return f"{row['controller']} ({row['weights']})" if by_weights and row["weights"] else row["controller"]


def _width(row: dict[str, Any], name: str) -> int:
    """How many columns ``name_1 .. name_n`` the rows have (those of ``row``; else the schema's width)."""
    return sum(1 for key in row if key.startswith(f"{name}_") and key.removeprefix(f"{name}_").isdigit()) or VECTORS[name]


def _vector(row: dict[str, Any], name: str, width: int | None = None) -> tuple[float, ...] | None:
    """A vector from its columns ``name_1 .. name_n`` (n = ``width``, by default counted in the row);
    ``None`` when they are all null."""
    n = _width(row, name) if width is None else width
    values = tuple(row.get(f"{name}_{i}") for i in range(1, n + 1))
    return None if all(v is None for v in values) else values


def _gains(row: dict[str, Any]) -> dict[str, float]:
    """The run's controller options from the ``gain_*`` columns (those its controller has)."""
    return {g: row[f"gain_{g}"] for g in GAIN_OPTIONS if row.get(f"gain_{g}") is not None}


def _swept_gains(row: dict[str, Any], swept: dict[str, int]) -> str:
    """The gains swept for the row's controller, as ``kx=25, kv=60``, or ``defaults``."""
    text = ", ".join(f"{g}={v:g}" for g, v in _gains(row).items() if f"{row['controller']}.{g}" in swept)
    return text or "defaults"


def swept_parameters(rows: list[dict[str, Any]]) -> dict[str, int]:
    """Parameters with more than one value across the rows -> number of values (gains as ``ctrl.k``)."""
    values: dict[str, set] = defaultdict(set)
    widths = {key: _width(rows[0], key) for key in _VECTORS} if rows else {}  # one table: the same columns
    for r in rows:
        for key in ("controller", "weights", *_SCALARS, "seed"):
            values[key].add(r[key])
        for key, width in widths.items():
            values[key].add(_vector(r, key, width))
        for g, v in _gains(r).items():
            values[f"{r['controller']}.{g}"].add(v)
    counts = {k: len(v - {None}) for k, v in values.items()}
    return {k: n for k, n in counts.items() if n > 1}


def _finite(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The runs that finished without diverging, with a finite error."""
    return [r for r in rows if status_of(r) == "ok" and np.isfinite(r["rms_tip_error_m"])]


def _failed(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in rows if status_of(r) == "failed"]


def _cell(text: str | None) -> str:
    """Text as one Markdown table cell: one line, pipes escaped."""
    return " ".join(str(text or "").split()).replace("|", "\\|")


def _failed_section(rows: list[dict[str, Any]]) -> list[str]:
    """The section that lists every failed run with its error (none without failed runs)."""
    failed = _failed(rows)
    if not failed:
        return []
    lines = ["## Failed runs", "", f"{len(failed)} runs raised an error and have no metrics.", "",
             "| controller | run_id | error |", "|---|---|---|"]
    return lines + [f"| {r['controller']} | {r['run_id']} | {_cell(r.get('error'))} |" for r in failed] + [""]


def losses_j(row: dict[str, Any]) -> float:
    """Copper + friction loss of a row [J] (its ``energy_balance``; NaN without one)."""
    return _row_losses(row) if row.get("energy_balance") else float("nan")


def _table(rows: list[dict[str, Any]], by_weights: bool) -> list[str]:
    """Markdown rows of the per-series statistics."""
    series: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        series[_series_label(r, by_weights)].append(r)
    lines = ["| controller | runs | failed | diverged | rms error median [mm] | max error worst [mm] | "
             "losses median [J] | losses range [J] | electrical median [J] | peak abs(u) max [V] | runs saturating |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for label, group in series.items():
        ok, failed = _finite(group), len(_failed(group))
        rms = np.array([r["rms_tip_error_m"] for r in ok]) * 1e3
        worst = np.array([r["max_tip_error_m"] for r in ok]) * 1e3
        lost = np.array([losses_j(r) for r in ok])
        electrical = np.array([r["electrical_energy_j"] for r in ok])
        width = _width(ok[0], "peak_voltage_v") if ok else 0
        u = max((max(_vector(r, "peak_voltage_v", width)) for r in ok), default=float("nan"))
        sat = sum((r["saturated_steps"] or 0) > 0 for r in group)
        stats = (f"{np.median(rms):.4g} | {worst.max():.4g} | {np.median(lost):.4g} | "
                 f"{lost.min():.4g} .. {lost.max():.4g} | {np.median(electrical):.4g} | {u:.3g}") if ok \
            else "— | — | — | — | — | —"
        lines.append(f"| {label} | {len(group)} | {failed} | {len(group) - len(ok) - failed} | {stats} | {sat} |")
    return lines


def _findings(rows: list[dict[str, Any]], by_weights: bool) -> str:
    """Sentences on the runs that finished and on the series' medians, computed from the rows."""
    ok, failed = _finite(rows), len(_failed(rows))
    bad = len(rows) - len(ok) - failed
    text = [f"{failed} of {len(rows)} runs failed (listed below)." if failed else ""]
    text.append(f"{bad} of {len(rows)} runs diverged or ended with a non-finite error." if bad
                else f"All {len(rows) - failed} runs {'that finished ' if failed else ''}ended with a finite error.")
    series: dict[str, list[dict]] = defaultdict(list)
    for r in ok:
        series[_series_label(r, by_weights)].append(r)
    rms = {k: float(np.median([r["rms_tip_error_m"] for r in g])) * 1e3 for k, g in series.items()}
    energy = {k: float(np.median([losses_j(r) for r in g])) for k, g in series.items()}
    if len(series) == 1:
        (label,) = series
        text.append(f"`{label}`: median RMS tip error {rms[label]:.4g} mm, median losses {energy[label]:.4g} J.")
    elif series:
        lo, hi = min(rms, key=rms.get), max(rms, key=rms.get)
        e_lo, e_hi = min(energy, key=energy.get), max(energy, key=energy.get)
        text.append(f"The median RMS tip error is lowest for `{lo}` ({rms[lo]:.4g} mm) and highest for `{hi}` "
                    f"({rms[hi]:.4g} mm); the median energy lost (copper + friction) is lowest for `{e_lo}` "
                    f"({energy[e_lo]:.4g} J) and highest for `{e_hi}` ({energy[e_hi]:.4g} J).")
    return " ".join(t for t in text if t)


def _model_line(rows: list[dict[str, Any]]) -> str:
    """The model, site and joint-limit options the runs used (each distinct value), from the rows."""
    def values(key: str, default: str = "-") -> str:
        seen = sorted({str(r.get(key) if r.get(key) is not None else default) for r in rows})
        return ", ".join(seen)

    line = (f"Model: {values('model_file', 'the shipped arm')}; motors {values('attach_motors', 'as in the model')}; "
            f"site {values('site', 'H')}; joint limits "
            f"{values('joint_limits', 'model')}; limit_gain {values('gain_limit_gain')}, limit_margin "
            f"{values('gain_limit_margin')}")
    past = sum(1 for r in rows if (r.get("limit_violated_steps") or 0) > 0)
    return line + (f"; {past} runs left a joint range (`limit_violated_steps` > 0)" if past else "")


def _summary(rows: list[dict[str, Any]], name: str, plots: list[Path], by_weights: bool) -> str:
    swept = swept_parameters(rows)
    requested = sum(r["mcap"] for r in rows)
    logged = sum(r["mcap_file"] is not None for r in rows)
    best = {}
    for r in _finite(rows):
        label = _series_label(r, by_weights)
        if label not in best or r["rms_tip_error_m"] < best[label]["rms_tip_error_m"]:
            best[label] = r
    lines = [f"# Campaign {name}", "",
             f"{len(rows)} runs; swept: " + (", ".join(f"{k} ({n} values)" for k, n in swept.items()) or "nothing"),
             "", _model_line(rows), "", f"MCAP: {requested} runs marked, {logged} logged (the `mcap_file` column names each log)",
             "", *_table(rows, by_weights), "", _findings(rows, by_weights), "",
             "## Lowest RMS tip error per controller", "",
             "| controller | run_id | rms error [mm] | losses [J] | duration [s] | motor scale | noise [rad] | gains |",
             "|---|---|---|---|---|---|---|---|"]
    for label, r in best.items():
        lines.append(f"| {label} | {r['run_id']} | {r['rms_tip_error_m'] * 1e3:.4g} | "
                     f"{losses_j(r):.4g} | {r['duration_s']:g} | {r['motor_scale']:g} | "
                     f"{r['noise_rad']:g} | {_swept_gains(r, swept)} |")
    lines += ["", *_failed_section(rows), "Plots: " + ", ".join(f"[{p.name}]({p.name})" for p in plots), ""]
    return "\n".join(lines)


def _plot_error_vs_energy(plt, rows: list[dict], path: Path, *, name: str, by_weights: bool) -> Path:
    fig, ax = plt.subplots(figsize=(10, 5.5), dpi=120)
    series: dict[str, list[dict]] = defaultdict(list)
    for r in _finite(rows):
        if np.isfinite(losses_j(r)):
            series[_series_label(r, by_weights)].append(r)
    for label, group in series.items():
        ax.scatter([losses_j(r) for r in group], [r["rms_tip_error_m"] * 1e3 for r in group],
                   label=f"{label} ({len(group)})", s=28, alpha=0.75, **_style(label))
    _log_axis(ax)
    ax.set_xlabel("energy lost: copper ∫ R i² dt + friction ∫ q̇ᵀ D q̇ dt [J]")
    ax.set_ylabel("RMS tip error [mm]")
    ax.set_title(f"Campaign {name}: tracking error against energy lost")
    ax.legend(title="controller (runs)", fontsize=9, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _parameter_values(rows: list[dict], param: str) -> list[float | None]:
    if "." in param:
        ctrl, gain = param.split(".")
        return [r.get(f"gain_{gain}") if r["controller"] == ctrl else None for r in rows]
    return [r[param] for r in rows]


def _plot_error_by_parameter(plt, rows: list[dict], path: Path, *, by_weights: bool) -> Path | None:
    params = [p for p in swept_parameters(rows) if p in _SCALARS or "." in p]
    ok = _finite(rows)
    if not params or not ok:
        return None
    cols = min(3, len(params))
    nrows = -(-len(params) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.6 * cols, 3.6 * nrows), dpi=120, squeeze=False)
    for ax, param in zip(axes.flat, params):
        by_series: dict[str, dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
        for r, v in zip(ok, _parameter_values(ok, param)):
            if v is not None:
                by_series[_series_label(r, by_weights)][v].append(r["rms_tip_error_m"] * 1e3)
        for label, points in by_series.items():
            xs = sorted(points)
            ax.plot(xs, [np.median(points[x]) for x in xs], ms=5, label=label, **_style(label))
        _log_axis(ax)
        ax.set_xlabel(_axis_label(param))
        ax.set_title(f"error against {param}", fontsize=10)
        ax.set_ylabel("median RMS tip error [mm]")
        ax.legend(fontsize=8)
    for ax in list(axes.flat)[len(params):]:
        ax.set_visible(False)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _pyplot():
    """``matplotlib.pyplot`` on the Agg backend, or None when the plots extra is not installed (summary only)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    return plt


def load_plotting() -> threading.Thread:
    """Import the plotting modules on a daemon thread and return it: a campaign starts it once a CPU has no
    chunk left to step, so that :func:`write_report` finds them loaded (an import that is still running
    when the report starts is waited for, as any import is)."""
    thread = threading.Thread(target=_pyplot, name="arm4dof-report-imports", daemon=True)
    thread.start()
    return thread


def write_report(table: pa.Table, out_dir: str | Path, *, name: str) -> list[Path]:
    """Write ``summary.md`` and the plots into ``out_dir``; return the files written."""
    plt = _pyplot()
    out = Path(out_dir)
    order = {name: i for i, name in enumerate(CONTROLLER_NAMES)}
    rows = sorted(table.to_pylist(), key=lambda r: (order.get(r["controller"], 99), r["weights"] or "", r["run_id"]))
    by_weights = len({r["weights"] for r in rows if r["weights"]}) > 1
    plots = []
    if plt is not None and _finite(rows):
        plots.append(_plot_error_vs_energy(plt, rows, out / "error_vs_energy.png", name=name, by_weights=by_weights))
        extra = _plot_error_by_parameter(plt, rows, out / "error_by_parameter.png", by_weights=by_weights)
        plots += [extra] if extra else []
    summary = out / "summary.md"
    summary.write_text(_summary(rows, name, plots, by_weights), encoding="utf-8")
    return [summary, *plots]

"""The campaign report's plots (matplotlib, Agg): ``error_vs_energy.png`` and ``error_by_parameter.png``
(see :mod:`.report`), and the plotting modules' import, which a campaign may start early.

Figures are ``matplotlib.figure.Figure`` objects drawn on the Agg canvas directly, without
``matplotlib.pyplot`` (whose import and figure manager add about 0.15 s and draw the same pixels)."""

from __future__ import annotations

import importlib
import sys
import threading
from collections import defaultdict
from pathlib import Path

import numpy as np

from arm4dof.experiments.palette import colour

from .report_rows import SCALARS, finished_runs, losses_j, series_label, swept_parameters

__all__ = ["plot_error_vs_energy", "plot_error_by_parameter", "figure_class", "load_plotting", "plotting_loaded"]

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
    """A log y axis labelled with plain numbers (0.5, 2, 10): powers of ten, with minor ticks labelled over
    one to two decades; under a decade, evenly spaced numbers (:func:`_log_or_linear_locator`)."""
    from matplotlib import ticker

    ax.set_yscale("log")
    ax.yaxis.set_major_locator(_log_or_linear_locator())
    ax.yaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    def minor(v: float, _: int) -> str:
        lo, hi = ax.get_ylim()
        mantissa = round(v / 10 ** np.floor(np.log10(v)), 6)
        return f"{v:g}" if 1 <= np.log10(hi / lo) <= 2 and mantissa in (2, 3, 5) else ""

    ax.yaxis.set_minor_formatter(ticker.FuncFormatter(minor))
    ax.grid(True, which="both", alpha=0.3)


def _log_or_linear_locator():
    """A log axis's major locator: ``LogLocator`` over a decade or more; under one (where the powers of ten
    and their 2, 3 and 5 multiples may all lie outside the view), ``MaxNLocator``'s evenly spaced values."""
    from matplotlib import ticker

    class LogOrLinear(ticker.LogLocator):
        def tick_values(self, vmin, vmax):
            if 0 < vmin < vmax < 10 * vmin:
                return ticker.MaxNLocator(nbins=5).tick_values(vmin, vmax)
            return super().tick_values(vmin, vmax)

    return LogOrLinear()


def _figure(figure, **options):
    """A ``figure(**options)`` on its own Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = figure(**options)
    FigureCanvasAgg(fig)
    return fig


def plot_error_vs_energy(figure, rows: list[dict], path: Path, *, name: str, by_weights: bool) -> Path:
    """RMS tip error against the energy lost, one series per controller; ``figure`` is :func:`figure_class`'s."""
    fig = _figure(figure, figsize=(10, 5.5), dpi=120)
    ax = fig.subplots()
    series: dict[str, list[dict]] = defaultdict(list)
    for r in finished_runs(rows):
        if np.isfinite(losses_j(r)):
            series[series_label(r, by_weights)].append(r)
    for label, group in series.items():  # saturated runs hollow: their losses leave out the current limit's share
        for hit in (False, True):
            part = [r for r in group if bool(r.get("saturated_steps")) == hit]
            if not part:
                continue
            style = _style(label)
            if hit:
                style.update(facecolors="none", edgecolors=style.pop("color"))
            ax.scatter([losses_j(r) for r in part], [r["rms_tip_error_m"] * 1e3 for r in part], s=28, alpha=0.75,
                       label=f"{label}{', drives saturated: losses not like for like' if hit else ''} ({len(part)})",
                       **style)
    _log_axis(ax)
    ax.set_xlabel("energy lost: copper ∫ R i² dt + friction ∫ q̇ᵀ D q̇ dt [J]")
    ax.set_ylabel("RMS tip error [mm]")
    legend = ax.legend(title="controller (runs)", fontsize=9, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    _beside_legend(fig, legend)
    _fit_title(fig, ax, f"Campaign {name}: tracking error against energy lost")
    fig.savefig(path)
    return path


#: Margins of a one-axes plot [in]: room for the y tick labels (``:g``, at most 6 characters) and the y label,
#: for the x tick labels and label, for the title, and right of the legend; and the least width of the axes.
_MARGINS_IN = {"left": 0.85, "bottom": 0.7, "top": 0.45, "right": 0.2, "axes": 5.0}

#: matplotlib's default sizes [pt] of the text the left, bottom and top margins hold; rcParams that make any of
#: them larger widen those margins in proportion (:func:`_text_scale`).
_DEFAULT_TEXT_PT = {"xtick.labelsize": 10.0, "ytick.labelsize": 10.0, "axes.labelsize": 10.0, "axes.titlesize": 12.0}


def _text_scale() -> float:
    """The largest ratio (at least 1) of the current rcParams' tick-label, axis-label and title sizes to
    :data:`_DEFAULT_TEXT_PT`."""
    from matplotlib import rcParams
    from matplotlib.font_manager import FontProperties

    return max(1.0, *(FontProperties(size=rcParams[key]).get_size_in_points() / default_pt
                      for key, default_pt in _DEFAULT_TEXT_PT.items()))


def _beside_legend(fig, legend) -> None:
    """Fit the figure's one axes and ``legend`` (anchored just right of the axes) into the figure: fixed
    margins for the tick labels, labels and title (:data:`_MARGINS_IN`, grown by :func:`_text_scale` under
    larger fonts) and, on the right, the legend's own width; a legend too wide for the axes to keep their
    least width widens the figure. Only the legend is laid out for this; ``tight_layout`` lays out every tick
    too, which cost a fresh process's first report 0.06-0.2 s more (``docs/performance.md``)."""
    scale = _text_scale()
    m = {**_MARGINS_IN, **{side: scale * _MARGINS_IN[side] for side in ("left", "bottom", "top")}}
    legend_in = legend.get_window_extent(fig.canvas.get_renderer()).width / fig.dpi
    width_in, height_in = fig.get_size_inches()
    width_in = max(width_in, m["left"] + 1.01 * m["axes"] + legend_in + m["right"])
    fig.set_size_inches(width_in, height_in)
    axes_in = (width_in - legend_in - m["right"] - m["left"]) / 1.01  # the legend's anchor: 1.01 axes widths
    fig.subplots_adjust(left=m["left"] / width_in, right=(m["left"] + axes_in) / width_in,
                        bottom=m["bottom"] / height_in, top=1.0 - m["top"] / height_in)


def _fit_title(fig, ax, title: str) -> None:
    """Set ``title`` over ``ax`` (laid out already), its font shrunk so that it is no wider than the axes: a long
    campaign name would otherwise run off the figure and over the legend."""
    text = ax.set_title(title)
    renderer = fig.canvas.get_renderer()
    axes_px = ax.get_window_extent(renderer).width
    for _ in range(3):  # glyph widths do not scale exactly with the size: measure again
        width_px = text.get_window_extent(renderer).width
        if width_px <= axes_px:
            break
        text.set_fontsize(text.get_fontsize() * 0.98 * axes_px / width_px)


def _parameter_values(rows: list[dict], param: str) -> list[float | None]:
    if "." in param:
        ctrl, gain = param.split(".")
        return [r.get(f"gain_{gain}") if r["controller"] == ctrl else None for r in rows]
    return [r[param] for r in rows]


def plot_error_by_parameter(figure, rows: list[dict], path: Path, *, by_weights: bool,
                            swept: dict[str, int] | None = None) -> Path | None:
    """Median RMS tip error against each swept numeric parameter (``swept``: :func:`swept_parameters` of
    ``rows``, computed when not given); ``None`` (no file) when none was swept."""
    params = [p for p in (swept_parameters(rows) if swept is None else swept) if p in SCALARS or "." in p]
    ok = finished_runs(rows)
    if not params or not ok:
        return None
    cols = min(3, len(params))
    nrows = -(-len(params) // cols)
    fig = _figure(figure, figsize=(4.6 * cols, 3.6 * nrows), dpi=120)
    axes = fig.subplots(nrows, cols, squeeze=False)
    for ax, param in zip(axes.flat, params):
        by_series: dict[str, dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
        for r, v in zip(ok, _parameter_values(ok, param)):
            if v is not None:
                by_series[series_label(r, by_weights)][v].append(r["rms_tip_error_m"] * 1e3)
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
    return path


#: What :func:`figure_class` imports: the Agg canvas that :func:`_figure` puts each figure on, and ``Figure``.
PLOTTING_MODULES = ("matplotlib.backends.backend_agg", "matplotlib.figure")


def figure_class():
    """``matplotlib.figure.Figure`` with the Agg canvas imported (:data:`PLOTTING_MODULES`), or None when the
    plots extra is not installed (summary only)."""
    try:
        modules = [importlib.import_module(name) for name in PLOTTING_MODULES]
    except ImportError:
        return None
    return modules[-1].Figure


def plotting_loaded() -> bool:
    """Whether this process has imported :data:`PLOTTING_MODULES` (what :func:`figure_class` imports)."""
    return all(name in sys.modules for name in PLOTTING_MODULES)


def load_plotting() -> threading.Thread:
    """Import the plotting modules on a daemon thread and return it: a campaign starts it once a CPU has no
    chunk left to step, so that :func:`write_report` finds them loaded (an import that is still running
    when the report starts is waited for, as any import is)."""
    thread = threading.Thread(target=figure_class, name="arm4dof-report-imports", daemon=True)
    thread.start()
    return thread

"""The campaign report's error-against-energy plot keeps every label inside the figure.

The plot is laid out from fixed margins and its legend's own width (``report_plots._beside_legend``), not by
``tight_layout``; these checks draw it and measure what was drawn: the axes with their tick labels, axis
labels and title, and the legend, each inside the figure, the legend right of the axes and clear of them,
for the widest labels a campaign can give (every criterion with both weights, errors and losses over
many decades).
"""

from __future__ import annotations

import itertools

import pytest

pytest.importorskip("matplotlib")

from arm4dof.experiments.campaign import report_plots  # noqa: E402
from arm4dof.experiments.campaign.spec_values import CONTROLLER_NAMES  # noqa: E402


def campaign_rows(errors_m: list[float], losses_j: list[float], weights: tuple[str | None, ...]) -> list[dict]:
    """Finished rows of every criterion with each weight, the errors and losses in turn."""
    rows = []
    values = itertools.cycle(zip(errors_m, losses_j))
    for name, w in itertools.product(CONTROLLER_NAMES, weights):
        for _ in range(3):
            error, loss = next(values)
            rows.append({"controller": name, "weights": w, "status": "ok", "rms_tip_error_m": error,
                         "energy_balance": {"copper_loss_j": 0.75 * loss, "friction_loss_j": 0.25 * loss}})
    return rows


def drawn_boxes(tmp_path, rows: list[dict], by_weights: bool, name: str = "a-long-campaign-name"):
    """The figure's, the axes' (labels, ticks and title; not the legend), the legend's and the title's boxes [px]
    as drawn."""
    figure = report_plots.figure_class()
    captured = {}
    original = report_plots._beside_legend

    def keep(fig, legend):
        original(fig, legend)
        captured.update(fig=fig, legend=legend)

    report_plots._beside_legend = keep
    try:
        report_plots.plot_error_vs_energy(figure, rows, tmp_path / "plot.png", name=name,
                                          by_weights=by_weights)
    finally:
        report_plots._beside_legend = original
    fig, legend = captured["fig"], captured["legend"]
    renderer = fig.canvas.get_renderer()
    ax = fig.axes[0]
    return (fig.bbox, ax.get_tightbbox(renderer, bbox_extra_artists=[]), legend.get_window_extent(renderer),
            ax.title.get_window_extent(renderer))


@pytest.mark.parametrize("by_weights", [False, True])
@pytest.mark.parametrize("errors_m, losses_j", [
    ([2e-5, 3e-5, 4e-5], [2.1, 2.12, 2.15]),  # one short decade: minor labels too
    ([1e-9, 1e-3, 0.5], [1e-4, 1.0, 5e4]),  # many decades, the widest tick labels
])
def test_labels_and_legend_stay_inside_the_figure(tmp_path, by_weights, errors_m, losses_j):
    weights = ("model", "paper") if by_weights else (None,)
    fig_box, axes_box, legend_box, _ = drawn_boxes(tmp_path, campaign_rows(errors_m, losses_j, weights), by_weights)
    for box, what in ((axes_box, "the axes with their labels"), (legend_box, "the legend")):
        assert box.x0 >= fig_box.x0 and box.y0 >= fig_box.y0, what
        assert box.x1 <= fig_box.x1 and box.y1 <= fig_box.y1, what
    assert legend_box.x0 > axes_box.x1, "the legend overlaps the axes"
    assert axes_box.width > 0.5 * fig_box.width, "the axes take less than half the figure's width"
    assert (tmp_path / "plot.png").stat().st_size > 0


def test_a_legend_too_wide_for_the_figure_widens_it(tmp_path):
    figure = report_plots.figure_class()
    fig = report_plots._figure(figure, figsize=(10, 5.5), dpi=120)
    ax = fig.subplots()
    ax.scatter([1.0], [2.0], label="a label far wider than any a campaign writes " * 4)
    legend = ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
    report_plots._beside_legend(fig, legend)
    fig.savefig(tmp_path / "wide.png")
    renderer = fig.canvas.get_renderer()
    fig_box, legend_box = fig.bbox, legend.get_window_extent(renderer)
    axes_box = ax.get_tightbbox(renderer, bbox_extra_artists=[])
    assert fig.get_size_inches()[0] > 10
    assert legend_box.x1 <= fig_box.x1 and legend_box.x0 > axes_box.x1 >= axes_box.x0 >= fig_box.x0
    assert ax.get_window_extent(renderer).width >= 0.99 * report_plots._MARGINS_IN["axes"] * fig.dpi


@pytest.mark.parametrize("rc", [{"font.size": 14}, {"ytick.labelsize": 16, "axes.labelsize": 14}])
def test_labels_stay_inside_the_figure_under_larger_fonts(tmp_path, rc):
    """A matplotlibrc with larger text (font.size, or the tick and label sizes) widens the margins with it."""
    import matplotlib

    rows = campaign_rows([1e-9, 1e-3, 0.5], [1e-4, 1.0, 5e4], (None,))
    with matplotlib.rc_context(rc):
        fig_box, axes_box, legend_box, title_box = drawn_boxes(tmp_path, rows, False)
    assert axes_box.x0 >= fig_box.x0 and axes_box.y0 >= fig_box.y0 and axes_box.y1 <= fig_box.y1
    assert legend_box.x1 <= fig_box.x1 and legend_box.y0 >= fig_box.y0
    # the larger title may reach past the axes' right edge, above the legend: they must not meet
    assert not legend_box.overlaps(title_box), "the legend overlaps the title"


@pytest.mark.parametrize("errors_m", [[6e-6, 7e-6, 8.5e-6], [1.1e-3, 1.2e-3, 1.4e-3]])
def test_a_y_range_within_a_decade_has_labelled_ticks(tmp_path, errors_m):
    """Errors between two powers of ten, away from 2, 3 and 5 times one, still get numbers on the y axis."""
    figure = report_plots.figure_class()
    fig = report_plots._figure(figure, figsize=(6, 4), dpi=100)
    ax = fig.subplots()
    ax.scatter([1.0, 2.0, 3.0], [e * 1e3 for e in errors_m])
    report_plots._log_axis(ax)
    fig.savefig(tmp_path / "decade.png")
    lo, hi = ax.get_ylim()
    shown = [t.get_text() for t in ax.yaxis.get_majorticklabels() + ax.yaxis.get_minorticklabels()
             if t.get_visible() and t.get_text() and lo <= t.get_position()[1] <= hi]
    assert len(shown) >= 2, f"y ticks in [{lo:g}, {hi:g}] mm labelled {shown}"



@pytest.mark.parametrize("name", ["a-campaign-named-after-its-spec-file-with-every-axis-it-sweeps", "x" * 150,
                                  "a-very-long-name-" * 6])
def test_a_long_campaign_name_keeps_the_title_over_the_axes(tmp_path, name):
    """The title, shrunk as needed, stays within the axes' width: inside the figure, clear of the legend."""
    rows = campaign_rows([2e-5, 3e-5, 4e-5], [2.1, 2.12, 2.15], (None,))
    fig_box, axes_box, legend_box, title_box = drawn_boxes(tmp_path, rows, False, name=name)
    assert title_box.x0 >= fig_box.x0 and title_box.x1 <= fig_box.x1 and title_box.y1 <= fig_box.y1
    assert title_box.x1 < legend_box.x0, "the title reaches over the legend"

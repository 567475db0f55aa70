"""Open against closed loop, and the energy balance's residual, over the timestep h.

Each criterion of :data:`~arm4dof.experiments.paper.PAPER_CONTROLLERS` runs the paper's reach
(T = 1 s) at every h of :data:`TIMESTEPS_S`, with its feedback gains as they are and with every
one of them at 0 (``arm4dof run --feedback off``). The observed order of a quantity e(h) is
the least-squares slope of log e against log h; an error e = C h^p has order p.

:func:`run_study` runs the grid, :func:`feedback_table` and :func:`residual_table` give the
Markdown tables, :func:`comparison_section` the section ``arm4dof paper --feedback-study`` writes
into comparison.md; ``benchmarks/h_study.py`` prints the tables and the wall time.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Sequence

import numpy as np

from arm4dof.experiments.energy_section import LIMIT_IN_RESIDUAL
from arm4dof.experiments.paper import PAPER_CONTROLLERS
from arm4dof.experiments.reach import FEEDBACK_MODES, run_reach

__all__ = ["TIMESTEPS_S", "run_study", "study_grid", "study_row", "submit_study", "observed_order", "feedback_table",
           "residual_table", "balance_ratio", "comparison_section", "timed_study", "runs_wall_s_sum"]

#: The criteria whose weight has the S of eq 96 (``--weights``).
SYNERGY_CRITERIA = ("velocity", "acceleration")
#: The timesteps of the study [s]: 2, 1, 0.5 and 0.25 ms.
TIMESTEPS_S = (2e-3, 1e-3, 5e-4, 2.5e-4)


def run_study(controllers: Sequence[str] = PAPER_CONTROLLERS, timesteps_s: Sequence[float] = TIMESTEPS_S,
              feedback: Sequence[str] = FEEDBACK_MODES, *, start: str = "consistent", weights: str = "model",
              progress: Callable[[str], None] | None = None, pool: Any = None) -> list[dict[str, Any]]:
    """One row per (criterion, feedback, h): the run's summary (metrics, ``energy_balance``,
    ``timestep_s``, ``feedback``, ``start``, ``weights``) without its trace, each criterion with its default
    options but S of eq 96, ``weights``, for the synergy criteria (velocity, acceleration).

    With ``pool`` (a :class:`~arm4dof.experiments.paper_pool.PaperPool`) the runs go to its workers
    (:func:`submit_study`); the rows are the same, in the same order."""
    futures = (submit_study(pool, controllers, timesteps_s, feedback, start=start, weights=weights)
               if pool is not None else None)
    rows = []
    for i, (name, mode, h) in enumerate(study_grid(controllers, timesteps_s, feedback)):
        rows.append(study_row(name, mode, h, start, weights) if futures is None else futures[i].result())
        if progress:
            progress(f"{name} feedback {mode} h {h * 1e3:g} ms")
    return rows


def study_grid(controllers: Sequence[str], timesteps_s: Sequence[float],
               feedback: Sequence[str]) -> list[tuple[str, str, float]]:
    """The study's (criterion, feedback mode, h [s]) in the order of its rows."""
    return [(name, mode, h) for name in controllers for mode in feedback for h in timesteps_s]


def study_row(name: str, mode: str, timestep_s: float, start: str, weights: str = "model") -> dict[str, Any]:
    """One row of :func:`run_study`: the summary of criterion ``name``'s run at h = ``timestep_s`` (S of eq 96
    ``weights`` where the criterion has one)."""
    w = weights if name in SYNERGY_CRITERIA else None
    return run_reach(name, weights=w, timestep_s=timestep_s, feedback=mode, start=start, keep_trace=False).summary


def submit_study(pool: Any, controllers: Sequence[str] = PAPER_CONTROLLERS, timesteps_s: Sequence[float] = TIMESTEPS_S,
                 feedback: Sequence[str] = FEEDBACK_MODES, *, start: str = "consistent",
                 weights: str = "model") -> list:
    """Submit each row of :func:`run_study` to ``pool``, the finest h (the costliest run) first; return
    the futures in the order of the rows."""
    grid = study_grid(controllers, timesteps_s, feedback)
    order = sorted(range(len(grid)), key=lambda i: grid[i][2])
    futures = {i: pool.submit(study_row, *grid[i], start, weights) for i in order}
    return [futures[i] for i in range(len(grid))]


def observed_order(h: Sequence[float], values: Sequence[float]) -> float:
    """The least-squares slope of log |values| against log h (NaN with fewer than two positive values)."""
    h, v = np.asarray(h, dtype=float), np.abs(np.asarray(values, dtype=float))
    keep = v > 0
    if keep.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(h[keep]), np.log(v[keep]), 1)[0])


def balance_ratio(balance: dict[str, float]) -> tuple[float, float]:
    """``(|residual|, sum of |terms|)`` of an ``energy_balance`` [J]: the terms without the residual."""
    total = sum(abs(v) for k, v in balance.items() if k != "residual_j")
    return abs(balance["residual_j"]), total


def _series(rows: list[dict[str, Any]], name: str, mode: str) -> list[dict[str, Any]]:
    """The rows of one criterion and feedback mode, coarsest h first."""
    return sorted((r for r in rows if r["controller"] == name and r["feedback"] == mode),
                  key=lambda r: -r["timestep_s"])


def _names(rows: list[dict[str, Any]]) -> list[str]:
    return list(dict.fromkeys(r["controller"] for r in rows))


def feedback_table(rows: list[dict[str, Any]]) -> list[str]:
    """Max tip error [mm] with feedback on and off at each h, and its observed order, one line per
    criterion and mode."""
    hs = sorted({r["timestep_s"] for r in rows}, reverse=True)
    lines = ["| criterion | feedback | " + " | ".join(f"h = {h * 1e3:g} ms" for h in hs) + " | order in h |",
             "|---|---|" + "---|" * (len(hs) + 1)]
    for name in _names(rows):
        for mode in FEEDBACK_MODES:
            series = _series(rows, name, mode)
            if not series:
                continue
            errors = [r["max_tip_error_m"] for r in series]
            cells = " | ".join(f"{e * 1e3:.4g}" for e in errors)
            order = observed_order([r["timestep_s"] for r in series], errors)
            lines.append(f"| {name} | {mode} | {cells} | {order:.2f} |")
    return lines


def residual_table(rows: list[dict[str, Any]], feedback: str = "on") -> list[str]:
    """The balance's residual per criterion and h: |residual|, sum of |terms|, their ratio, the order of
    |residual| from the next coarser h, the saturated steps."""
    lines = ["| criterion | h [ms] | residual [J] | Σ\\|terms\\| [J] | ratio | order | saturated steps |",
             "|---|---|---|---|---|---|---|"]
    for name in _names(rows):
        prev = None
        for r in _series(rows, name, feedback):
            res, total = balance_ratio(r["energy_balance"])
            h = r["timestep_s"]
            order = "" if prev is None else f"{observed_order([prev[0], h], [prev[1], res]):.2f}"
            lines.append(f"| {name} | {h * 1e3:g} | {r['energy_balance']['residual_j']:+.3e} | {total:.3f} | "
                         f"{res / total:.2e} | {order} | {r['saturated_steps']} |")
            prev = (h, res)
    return lines


def _span(values: Sequence[float], fmt: str) -> str:
    """'low-high' of ``values`` in format ``fmt``, or the one value when both print alike."""
    low, high = format(min(values), fmt), format(max(values), fmt)
    return low if low == high else f"{low}-{high}"


def _summary_sentence(rows: list[dict[str, Any]]) -> str:
    """What the tables show, from their numbers: the criteria whose gains change the error (by more
    than half at the coarsest h), their open- and closed-loop errors at the h nearest 1 ms and the
    open loop's order, then the criteria whose gains do not."""
    both = [n for n in _names(rows) if _series(rows, n, "off") and _series(rows, n, "on")]
    coarse = {n: (_series(rows, n, "off")[0]["max_tip_error_m"], _series(rows, n, "on")[0]["max_tip_error_m"])
              for n in both}
    same = [n for n in both if coarse[n][0] < 1.5 * coarse[n][1]]
    moved = [n for n in both if n not in same]
    text = ""
    if moved:
        h1 = min({r["timestep_s"] for r in rows}, key=lambda h: abs(h - 1e-3))
        at = {(r["controller"], r["feedback"]): r["max_tip_error_m"] * 1e3 for r in rows if r["timestep_s"] == h1}
        e_off, e_on = [at[n, "off"] for n in moved], [at[n, "on"] for n in moved]
        orders = [observed_order([r["timestep_s"] for r in s], [r["max_tip_error_m"] for r in s])
                  for s in (_series(rows, n, "off") for n in moved)]
        text = (f"For {', '.join(f'`{n}`' for n in moved)}, at h = {h1 * 1e3:g} ms the open-loop error is "
                f"{_span(e_off, '.3g')} mm, against {_span(e_on, '.3g')} mm with feedback; open loop "
                f"{'its' if len(moved) == 1 else 'their'} observed order in h is {_span(orders, '.2f')}.")
    if same:
        text += f" For {', '.join(f'`{n}`' for n in same)} the gains change the error by less than half."
        if "geometric" in same:
            text += " The geometric criterion's Δx starts from the measured tip, feedback that no gain switches off."
    return text.strip()


def _setting_sentence(rows: list[dict[str, Any]]) -> str:
    """The S of eq 96 and the start rule the study's runs used, from its rows (each distinct value)."""
    def values(key: str, only: Sequence[str] | None = None) -> str:
        seen = dict.fromkeys(f"`{r[key]}`" for r in rows if only is None or r["controller"] in only)
        return ", ".join(seen) or "none (no synergy criterion)"

    return (f"The study's runs: S of eq 96 {values('weights', SYNERGY_CRITERIA)} (velocity, acceleration), start "
            f"{values('start')}, the whole reach (T = " + ", ".join(dict.fromkeys(f"{r['duration_s']:g}" for r in rows))
            + " s).")


def _saturated_residuals(rows: list[dict[str, Any]], feedback: str = "on") -> list[str]:
    """A sentence naming the residual table's runs whose drives saturated, where the residual also holds what
    a current-limited drive would dissipate (empty when none did)."""
    hit = [f"`{r['controller']}` at h = {r['timestep_s'] * 1e3:g} ms ({r['saturated_steps']} steps)"
           for r in rows if r["feedback"] == feedback and r["saturated_steps"]]
    return [f"Not discretisation error alone where the drives saturated: {', '.join(hit)}; {LIMIT_IN_RESIDUAL}.",
            ""] if hit else []


def comparison_section(rows: list[dict[str, Any]], wall_s: float | None = None) -> list[str]:
    """The comparison.md section: both tables, a sentence from their numbers and how to re-run it; with
    ``wall_s`` (:func:`timed_study`'s elapsed time [s]) also the time the runs took."""
    out = ["## Open loop against closed loop", "",
           "The paper's scheme is open loop. Each criterion below runs with its feedback gains as shipped "
           "(`on`) and with every gain of `kx, kp, kd, kq, kv, kf` at 0 (`off`, `arm4dof run --feedback off`); "
           "max tip error [mm] at each timestep h, and its observed order in h (least-squares slope of log error "
           "against log h).", "", _setting_sentence(rows), "", *feedback_table(rows), "", _summary_sentence(rows), "",
           "## Energy balance residual against h", "",
           "The residual of the energy balance (feedback on) is the time discretisation's error: it should "
           "shrink at the integrator's order (Euler: 1) while every term stays.", "", *residual_table(rows), "",
           *_saturated_residuals(rows)]
    if wall_s is not None:
        out += [f"The study's {len(rows)} runs took {runs_wall_s_sum(rows):.1f} s of wall time summed over the runs, "
                f"and {wall_s:.1f} s elapsed from their start to the last one's end (in the worker processes, beside "
                "the paper's other jobs; every criterion: `arm4dof paper --feedback-study`, or "
                "`python benchmarks/h_study.py`).", ""]
    return out


def timed_study(**kwargs) -> tuple[list[dict[str, Any]], float]:
    """:func:`run_study` and the time it took [s], elapsed from its start to its last row (with a pool, the
    workers may run other jobs meanwhile: :func:`runs_wall_s_sum` is the runs' own)."""
    began = time.perf_counter()
    rows = run_study(**kwargs)
    return rows, time.perf_counter() - began


def runs_wall_s_sum(rows: list[dict[str, Any]]) -> float:
    """The study's runs' own wall times (``wall_time_s``), summed [s]: the same whether they ran one after
    another or side by side in a pool, but longer when they share the CPUs with other work."""
    return float(sum(r["wall_time_s"] for r in rows))

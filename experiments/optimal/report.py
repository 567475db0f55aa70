"""The outputs of ``arm4dof optimal`` that need no solver: optimal.json's reading, the figure, comparison.md's section.

Every sentence of the section is formed from the numbers of optimal.json; nothing here imports CasADi,
so ``arm4dof paper`` can add the section of an existing optimal.json to comparison.md at no cost.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from arm4dof.envs.logs.outputs import AtomicOutput

__all__ = ["OPTIMAL_JSON", "read_optimal", "optimal_section", "paper_differences", "solver_warnings", "write_figure"]

#: The file ``arm4dof optimal`` writes into its output directory.
OPTIMAL_JSON = "optimal.json"


def read_optimal(out: Path) -> dict[str, Any] | None:
    """optimal.json of directory ``out``, or None when there is none or it is not one that
    :func:`optimal_section` renders (malformed, or of an older layout): comparison.md then has no section."""
    try:
        data = json.loads((Path(out) / OPTIMAL_JSON).read_text())
        optimal_section(data)
    except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError, ZeroDivisionError):
        return None
    return data


def _vec(v) -> str:
    return "(" + ", ".join(f"{x:.3f}" for x in v) + ")"


def _table(criteria: dict[str, dict]) -> list[str]:
    lines = ["| whole-reach cost | local run | local cost | global cost | ratio | max \\|q_local − q_global\\| [rad] "
             "| q(T), global [rad] | q(T), local [rad] | optimum off eq 90: knots, between [mm] | playback max err [mm] "
             "| IPOPT iterations, wall [s] |",
             "|" + "---|" * 11]
    for name, e in criteria.items():
        s = e["solver"]
        lines.append(f"| {name} | {e['local_run']} | {e['local_cost']:.5g} | {e['global_cost']:.5g} | {e['ratio']:.4f} | "
                     f"{max(e['max_abs_q_local_minus_global_rad']):.3f} | {_vec(e['q_final_rad'])} | "
                     f"{_vec(e['local_q_final_rad'])} | {e['path_error_m']['knots'] * 1e3:.2g}, "
                     f"{e['path_error_m']['dense'] * 1e3:.3g}{'' if e['path_error_m']['within_tolerance'] else ' (!)'} | "
                     f"{e['playback_path_error_max_m'] * 1e3:.3f} | "
                     f"{s['iterations']}, {s['wall_s']:.1f} |")
    return lines


def solver_warnings(data: dict[str, Any]) -> list[str]:
    """One sentence per criterion whose solve IPOPT ended at another status than Solve_Succeeded (CasADi counts
    Solved_To_Acceptable_Level as solved), naming the tolerances its optimum then meets."""
    t = data["options"]["tolerances"]
    acceptable = (f"acceptable_tol = {t['acceptable_tol']:g}, acceptable_constr_viol_tol = "
                  f"{t['acceptable_constr_viol_tol']:g}" if "acceptable_tol" in t else "IPOPT's acceptable level")
    return [f"WARNING: IPOPT ended the `{n}` solve with {e['solver']['status']}, not Solve_Succeeded: its optimum "
            f"meets {acceptable}, not tol = {t['tol']:g}, constr_viol_tol = {t['constr_viol_tol']:g}."
            for n, e in data["criteria"].items() if e["solver"]["status"] != "Solve_Succeeded"]


def _extremes(values: dict[str, float], what: str, fmt) -> str:
    """'most under `a` (x) and least under `b` (y)', or 'under `a` (x)' for one entry."""
    if len(values) == 1:
        (name, value), = values.items()
        return f"under `{name}` ({fmt(value)}), the one cost computed"
    high, low = max(values, key=values.get), min(values, key=values.get)
    return f"{what[0]} under `{high}` ({fmt(values[high])}) and {what[1]} under `{low}` ({fmt(values[low])})"


def _sentences(criteria: dict[str, dict]) -> list[str]:
    ratio = {n: e["ratio"] for n, e in criteria.items()}
    above = [n for n, e in criteria.items() if not e["global_cost"] <= e["local_cost"]]
    out = ["Over the whole reach the optimum's cost, as a share of its local run's, is " + _extremes(
        ratio, ("highest", "lowest"), lambda r: f"{100 * r:.1f} %") + "."]
    if above:
        out.append(_above_sentence(criteria, above, ratio))
    else:
        count = "the one cost" if len(criteria) == 1 else f"all {len(criteria)} costs"
        out.append(f"Under {count} the optimum costs no more than the local run, by the same quadrature.")
    move = {n: max(e["max_abs_q_local_minus_global_rad"]) for n, e in criteria.items()}
    out.append("The joint paths differ " + _extremes(move, ("most", "least"), lambda m: f"up to {m:.4f} rad") + ".")
    off = [n for n, e in criteria.items() if not e["path_error_m"]["within_tolerance"]]
    if off:
        out.append("WARNING: between the knots the optimum of " + ", ".join(
            f"`{n}` strays {criteria[n]['path_error_m']['dense'] * 1e3:.3g} mm" for n in off) + " from eq 90, above "
            f"the tolerance of {criteria[off[0]]['path_error_m']['tolerance_m'] * 1e3:g} mm (marked (!)): its cost "
            "is partly paid for by leaving the path; more intervals bring it back.")
    errors = [e["playback_path_error_max_m"] * 1e3 for e in criteria.values()]
    gains = {e["local_run"]: ", ".join(f"{k} = {v:g}" for k, v in e["playback_gains"].items() if v)
             for e in criteria.values()}
    spread = f"{min(errors):.3f}" if len(errors) == 1 else f"{min(errors):.3f} to {max(errors):.3f}"
    out.append("Played back through the motors with feed-forward torque and the feedback gains of the local run "
               "it is compared with (" + "; ".join(f"{n}: {g or 'none'}" for n, g in gains.items()) + "), the "
               f"{'optimum keeps' if len(errors) == 1 else 'optima keep'} the tip within {spread} mm of eq 90.")
    sens = {n: e["ratio_by_estimator"] for n, e in criteria.items()}
    out.append("How the local cost is read from the run's log matters: the ratio under " + "; ".join(
        f"`{n}` is {min(r.values()):.4g} to {max(r.values()):.4g} over the "
        f"{len(r)} estimators ({', '.join(f'{k} {v:.4g}' for k, v in r.items())})" for n, r in sens.items())
        + f"; the table's is {next(iter(criteria.values()))['local_cost_estimator']}.")
    vs_velocity = [n for n, e in criteria.items() if e["local_run"] == "velocity" and n != "velocity"]
    if vs_velocity:
        one = len(vs_velocity) == 1
        out.append(f"The motor-control model{'' if one else 's'} (" + ", ".join(f"`{n}`" for n in vs_velocity)
                   + f") {'has' if one else 'have'} no local criterion; {'it is' if one else 'they are'} set against "
                   "the velocity criterion's run, the paper's human-like motion, which costs " + ", ".join(
                       f"{1 / ratio[n]:.2f} times the `{n}` optimum" for n in vs_velocity) + ".")
    return out


def _above_sentence(criteria: dict[str, dict], above: list[str], ratio: dict[str, float]) -> str:
    """Why the global cost exceeds the local one under ``above``: where the local run's spline fit (the point its
    cost is read at) is off eq 90 at the knots beyond the tolerance, it is no feasible point of the problem and
    bounds nothing; otherwise IPOPT's optimum is a local one."""
    def fit_off(n: str) -> bool:
        return not criteria[n].get("local_fit", {}).get("feasible_within_tolerance", True)

    def one(n: str) -> str:
        e = criteria[n]
        text = (f"`{n}` (by {100 * (ratio[n] - 1):.3g} %, the optimum {e['path_error_m']['dense'] * 1e3:.3g} mm "
                f"off eq 90 between knots, IPOPT {e['solver']['status']}")
        if fit_off(n):
            fit = e["local_fit"]
            text += ("; the local run's spline fit, where its cost is read, is "
                     f"{fit['knots_path_error_m'] * 1e3:.3g} mm off eq 90 at the knots and starts "
                     f"{fit['start_q_offset_rad']:.3g} rad from q0: no feasible "
                     "point of the problem, so its cost bounds nothing; more intervals bring it onto the path")
        return text + ")"

    tail = ("" if all(fit_off(n) for n in above)
            else ": where the local fit is on the path, IPOPT's optimum is a local one of a non-convex problem")
    return "The global cost exceeds the local one under " + ", ".join(one(n) for n in above) + tail + "."


def paper_differences(summary: dict[str, Any], opts: dict[str, Any]) -> list[str]:
    """How the runs of optimal.json (its ``options``) differ from the paper run of ``summary`` (summary.json):
    S (``--weights``), T, the horizon (``--horizon-s``), the start rule (``--start``), the feedback and the
    reach's points, each as 'what: here, there'; empty when they agree on everything both record."""
    ours, run = opts.get("local_run_settings") or {}, summary.get("run") or {}
    first = next(iter(summary["controllers"].values()))
    reach = (first.get("provenance") or {}).get("reach") or {}
    theirs = {"weights": summary.get("weights"), "duration_s": run.get("duration_s"), "horizon_s": run.get("horizon_s"),
              "start": first.get("start"), "feedback": (first.get("provenance") or {}).get("feedback")}
    ours = {"duration_s": opts["reach"]["duration_s"], "horizon_s": opts["reach"]["duration_s"], **ours}
    names = {"weights": "S (--weights)", "duration_s": "T [s]", "horizon_s": "the horizon [s] (--horizon-s)",
             "start": "the start rule (--start)", "feedback": "the feedback"}
    out = [f"{names[k]} {_show(ours[k])} here, {_show(theirs[k])} there" for k in names
           if ours.get(k) is not None and theirs[k] is not None and not _same(ours[k], theirs[k])]
    out += [f"{k.removesuffix('_m')} point {_vec(opts['reach'][k])} m here, {_vec(reach[k])} m there"
            for k in ("start_m", "end_m", "bump_m") if reach.get(k) is not None and not _same(opts["reach"][k], reach[k])]
    return out


def _same(a, b) -> bool:
    if isinstance(a, str) or isinstance(b, str):
        return a == b
    return bool(np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=1e-9, atol=1e-9))


def _show(value) -> str:
    return f"`{value}`" if isinstance(value, str) else f"{value:g}"


def optimal_section(data: dict[str, Any], paper: dict[str, Any] | None = None) -> list[str]:
    """comparison.md's lines for an optimal.json (:func:`read_optimal`); with ``paper`` (the summary.json of the
    paper run the section goes beside), a first sentence naming every way the two differ (:func:`paper_differences`).

    Raises:
        ValueError: When it holds no criteria (KeyError, TypeError where it is malformed).
    """
    criteria, opts = data["criteria"], data["options"]
    if not criteria:
        raise ValueError("optimal.json holds no criteria")
    r = opts["reach"]
    differ = paper_differences(paper, opts) if paper else []
    return [
        "## The whole-reach optimum beside the local criteria (`arm4dof optimal`)", "",
        *([f"**Not like for like:** this section's runs (its local runs are its own, not the paper run's above) "
           f"differ from the paper run above in {'; '.join(differ)}.", ""] if differ else []),
        f"Each cost integrated over the reach of eq 90 from {_vec(r['start_m'])} to {_vec(r['end_m'])} m (bump "
        f"{_vec(r['bump_m'])} m, T = {r['duration_s']:g} s) and minimised by {opts['solver']} (N = {opts['intervals']} intervals, "
        f"tol = {opts['tolerances']['tol']:g}); {opts['path_constraint']}; start: {opts['start_rule']}; motor limits: "
        f"{opts['motor_limits']}. Both costs of a row are the same quadrature, {opts['quadrature']}; for the local "
        f"cost, {opts['local_cost_of_a_run']}.", "",
        *_table(criteria), "", " ".join([*solver_warnings(data), *_sentences(criteria), _end_sentence(criteria, opts)]),
        "",
    ]


def _end_sentence(criteria: dict[str, dict], opts: dict[str, Any]) -> str:
    """What the end rule is and how fast the joints still move at T, local and global, from the numbers."""
    moving = {n: (e["local_qd_final_norm_rad_s"], e["qd_final_norm_rad_s"]) for n, e in criteria.items()}
    return (f"At T the end is {opts['end_rule']}: |qd(T)| local against global is " + ", ".join(
        f"{a:.3g} against {b:.3g} rad/s under `{n}`" for n, (a, b) in moving.items()) + ".")


def write_figure(out: Path, comparisons) -> None:
    """optimal_joints.png: q(t) of each local run (dashed) against its whole-reach optimum, one row per cost."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from arm4dof.experiments.palette import colour

    rows, cols = len(comparisons), comparisons[0].optimum.q_rad.shape[1]
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 2.4 * rows + 0.8), sharex=True, squeeze=False)
    for r, comp in enumerate(comparisons):
        tr, opt = comp.local.trace, comp.optimum
        for j in range(cols):
            ax = axes[r, j]
            ax.plot(tr.time_s, tr.q_rad[:, j], color=colour(comp.local.summary["controller"]), ls="--", lw=1.3,
                    label=f"local: {comp.local.summary['controller']}")
            ax.plot(opt.time_s, opt.q_rad[:, j], color="black", lw=1.1, label=f"whole reach: {comp.criterion}")
            ax.set_ylabel(f"q{j + 1} [rad]")
            ax.grid(alpha=0.3)
        axes[r, 0].legend(fontsize=7, loc="best")
        axes[r, 0].set_title(f"{comp.criterion}: ratio {comp.global_cost / comp.local_cost:.3f}", fontsize=9, loc="left")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle("Joint angles: each cost's local run (dashed; the legend names its criterion) against the "
                 "cost's whole-reach optimum (black)")
    fig.tight_layout()
    with AtomicOutput(Path(out) / "optimal_joints.png") as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)

"""comparison.md of ``arm4dof paper``: the paper's one checkable result, then the criteria side by side.

Every sentence about a result is formed from the numbers of ``summary.json`` (the ``summary``
dict of :func:`arm4dof.experiments.paper_outputs.write_summary`); the fixed sentences state
what the paper shows and what the project adds, which are not results of a run.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["comparison_text", "describe_options", "ends_at_t"]

#: Option names as the table shows them, and their units.
_SHOWN = {"weights": ("S", ""), "w": ("w", ""), "kx": ("k_x", "1/s"), "kp": ("k_p", "1/s²"), "kd": ("k_d", "1/s"),
          "kq": ("k_q", "1/s²"), "kv": ("k_v", "1/s"), "kf": ("k_f", "1/s"), "regularisation": ("κ", "kg m²"),
          "null_damping": ("k_n", "1/s"), "solver": ("solver", ""), "difference": ("q̈_r", ""),
          "constraint": ("constraint", "")}


def _constraint(c: dict[str, Any]) -> str:
    """Synergy rows A q = b, one equation per row: '-0.6667 q3 + q4 = 0'."""
    def row(a, b) -> str:
        terms = [(f"{x:.4g} " if abs(x) != 1 else ("-" if x < 0 else "")) + f"q{j + 1}" for j, x in enumerate(a) if x]
        text = " ".join(t if i == 0 else ("- " + t[1:] if t.startswith("-") else "+ " + t) for i, t in enumerate(terms))
        return f"{text or '0'} = {b:.4g}"

    return "; ".join(row(a, b) for a, b in zip(c["matrix"], c["offset"]))


def _weight(w: NDArray) -> str:
    """W as I, diag(...) or its rows."""
    if np.array_equal(w, np.eye(len(w))):
        return "I"
    if np.array_equal(w, np.diag(np.diag(w))):
        return "diag(" + ", ".join(f"{x:.4g}" for x in np.diag(w)) + ")"
    return "[" + ", ".join("[" + ", ".join(f"{x:.4g}" for x in r) + "]" for r in w) + "]"


def describe_options(options: dict[str, Any]) -> str:
    """The options that shape a criterion, compactly (W and the synergy rows written out; damping thresholds are
    left out)."""
    parts = []
    if "weight" in options:
        parts.append(f"W = {_weight(np.asarray(options['weight'], dtype=float))}")
    for key, (label, unit) in _SHOWN.items():
        if key not in options:
            continue
        value = options[key]
        if isinstance(value, list) and all(isinstance(v, (int, float)) for v in value):
            value = "1" if all(v == 1 for v in value) else "(" + ", ".join(f"{v:g}" for v in value) + ")"
        elif isinstance(value, float):
            value = f"{value:g}"
        elif key == "constraint" and isinstance(value, dict):
            value = _constraint(value)
        elif isinstance(value, (list, dict)):
            value = "given"
        parts.append(f"{label} = {value}" + (f" {unit}" if unit else ""))
    return ", ".join(parts)


#: The paper's misprints (facts of the paper, not results of a run; docs/paper-notes.md has a test for each).
_MISPRINTS = (
    "- Eqs 93-95: the Jacobian entries j11, j14, j22 and j23 are not the derivatives of eq 89 (at q = 0 the printed "
    "j23 is +1, the true one -1); the project takes J from MuJoCo.",
    "- Eq 96: a22 is printed 49/12 kg m²; three 1 kg, 1 m thin rods give 5/3 (`--weights paper` keeps the printed S).",
    "- Eq 52 (and A9): the second term is multiplied by I - J J_W^PI, which is 0 for a full-rank J; the derivative "
    "of J_W^PI xd has a null-space term instead, which the velocity criterion keeps.",
    "- Appendix A inverts J^T W J, which has rank 3 at most for the 3x4 J.",
    "- Eqs 75, 78, 81, 84: the skew matrix in Rodrigues' formula carries the exponent -2; only its square makes sense.",
    "- Eq 70: the gradient of eq 64's absolute-value term is written sgn(qd) sgn(Q_u) qd, entry by entry; the "
    "gradient is one sign, sgn(sum w qd Q), times w qd (the weights w also drop out from eq 68 on).",
)


def _paper_section(check: dict[str, dict] | None) -> list[str]:
    if not check:
        return ["## What the paper reports", "", "The check against eq 50 was not run for these results.", ""]
    t = next(iter(check.values()))["time_s"]
    rows = [f"| S of eq 96 | q(t = {t:g} s), eq 50 integrated by RK4 [rad] | q(t = {t:g} s), closed loop [rad] | "
            "largest difference [rad] |", "|---|---|---|---|"]
    for s, c in check.items():
        rows.append(f"| {s} | {_vec(c['kinematic_q_final_rad'])} | {_vec(c['closed_loop_q_final_rad'])} | "
                    f"{c['difference_rad']:.2e} |")
    worst = max(check, key=lambda s: check[s]["difference_rad"])
    diffs = {f"{c['difference_rad']:.2e}" for c in check.values()}  # as the table prints them
    which = "the same difference for both" if len(diffs) == 1 else f"the larger difference with S = {worst}"
    return [
        "## What the paper reports, and the one result checked against it", "",
        "The paper's Fig. 6 shows the joint motion of the velocity criterion only, as curves without numbers; "
        "it gives no figure for the other criteria, the motors or the tracking error. What can be checked is "
        "the joint path its eq 50 defines: qd = J_W^PI xd_ref(t), integrated here without dynamics (RK4, "
        "`arm4dof.experiments.kinematic_reference`), against the closed loop's q(T) in MuJoCo.", "",
        *rows, "",
        f"At t = {t:g} s the closed loop lies within {check[worst]['difference_rad']:.1e} rad of eq 50's path for "
        f"both S ({which}); both follow {check[worst].get('reference', 'eq 90')}, "
        "and the path's W = w wᵀ + S is built from S typed in (`kinematic_reference.S_KG_M2`), not by the "
        "controllers' code.", "",
    ]


def _vec(v) -> str:
    return "(" + ", ".join(f"{x:.4f}" for x in v) + ")"


def _criteria_table(metrics: dict[str, dict]) -> list[str]:
    head = ("| criterion | options | max err [mm] | rms err [mm] | KE(0) [J] | electrical energy [J] | "
            "∫E_k dt [J s] | ∫criterion dt | \\|q̇(T)\\| [rad/s] | peak \\|u\\| [V] | saturated steps |")
    lines = [head, "|" + "---|" * 11]
    for name, m in metrics.items():
        lines.append(
            f"| {name} | {describe_options(m['options'])} | {m['max_tip_error_m'] * 1e3:.4f} | "
            f"{m['rms_tip_error_m'] * 1e3:.4f} | {m['kinetic_energy_start_j']:.3f} | {m['electrical_energy_j']:.3f} | "
            f"{m['kinetic_energy_integral']:.3f} | {m['criterion_integral']:.4g} | {m['qd_final_norm_rad_s']:.3f} | "
            f"{' '.join(f'{v:.1f}' for v in m['peak_voltage_v'])} | {m['saturated_steps']} |")
    return lines


def _criteria_sentences(metrics: dict[str, dict], run: dict[str, Any]) -> list[str]:
    by = lambda key: sorted(metrics, key=lambda n: metrics[n][key])  # noqa: E731
    ke0 = {n: m["kinetic_energy_start_j"] for n, m in metrics.items()}
    moving = {n: m["qd_final_norm_rad_s"] for n, m in metrics.items()}
    saturated = [n for n, m in metrics.items() if m["saturated_steps"]]
    out = [f"The largest tip error of any criterion is {max(m['max_tip_error_m'] for m in metrics.values()) * 1e3:.3f} "
           f"mm (`{by('max_tip_error_m')[-1]}`); `{by('max_tip_error_m')[0]}` tracks most closely."]
    if max(ke0.values()) - min(ke0.values()) > 1e-3 * max(1.0, max(ke0.values())):
        out.append(f"The criteria start with kinetic energies from {min(ke0.values()):.2f} J (`{min(ke0, key=ke0.get)}`) "
                   f"to {max(ke0.values()):.2f} J (`{max(ke0, key=ke0.get)}`), which the drives can return to the "
                   "supply: raw electrical energy does not rank them.")
    last = f"the last sample, t = {run['horizon_s']:g} s of T = {run['duration_s']:g} s,"
    if ends_at_t(run) or run["horizon_s"] > run["duration_s"]:  # the reference is at rest: what moves is self-motion
        where = "in its null space at t = T" if ends_at_t(run) else f"in its null space at {last}"
    else:
        where = f"at {last}"
    out.append(f"The arm moves fastest {where} under `{max(moving, key=moving.get)}` (|q̇| = {max(moving.values()):.3f} "
               f"rad/s) and slowest under `{min(moving, key=moving.get)}` ({min(moving.values()):.3f} rad/s).")
    if saturated:
        out.append("The motors saturate under " + ", ".join(f"`{n}` ({metrics[n]['saturated_steps']} steps)"
                                                          for n in saturated) + ".")
    return out


def _eq64_sentences(metrics: dict[str, dict]) -> list[str]:
    out = []
    for name, m in metrics.items():
        e = m.get("eq64_excess_over_optimum")
        if e is None:
            continue
        if abs(e["max"]) < 1e-9:
            out.append(f"`{name}` commands eq 64's optimum at every one of its {e['steps']} states.")
        else:
            out.append(f"Along its run, the eq 64 cost of `{name}`'s torque is {100 * e['median']:.0f} % above eq 64's "
                       f"optimum at the same state (median), {100 * e['max']:.0f} % at worst.")
    plain = metrics.get("energy", {}).get("sgn_iteration_at_its_states")
    if plain:
        kink = "exactly the states" if plain["cycled_exactly_at_the_kink"] else "states that are not all those"
        out.append(f"The paper's sgn iteration (eqs 70-72), run at each of `energy`'s {plain['problems']} states, reaches "
                   f"the optimum at {plain['problems'] - plain['cycled']} and cycles between sgn = +1 and -1 at "
                   f"{plain['cycled']}, {kink} where the optimum lies on the kink p^T Q = 0; there its better iterate "
                   f"costs {100 * plain['median_gap_when_cycled']:.1f} % more than the optimum (median, "
                   f"{100 * plain['max_gap_when_cycled']:.1f} % at worst). `python -m arm4dof.experiments.energy_study` "
                   "repeats this over random states.")
    return out


def ends_at_t(run: dict[str, Any]) -> bool:
    """Whether the runs of a paper summary's ``run`` record end at t = T (within half a step), neither cut short
    nor run past it by ``--horizon-s``."""
    return abs(run["horizon_s"] - run["duration_s"]) < 0.5 * run["timestep_s"]


def _stopped(run: dict[str, Any], study: bool) -> str:
    """Where the criteria's runs ended, when ``--horizon-s`` moved it off T (their tables then cover 0 .. that t;
    the open-loop ``study``, when there is one, always runs the whole reach)."""
    if ends_at_t(run):
        return ""
    how = "stopped at" if run["horizon_s"] < run["duration_s"] else "continued to"
    return (f", the criteria's runs {how} t = {run['horizon_s']:g} s (--horizon-s"
            + ("; the open-loop study's run to T" if study else "") + ")")


def comparison_text(summary: dict[str, Any], extra: list[str] | None = None) -> str:
    """The whole of comparison.md; ``extra`` lines (the energy balance, a study) follow the criteria."""
    metrics, check = summary["controllers"], summary.get("paper_check")
    run = summary["run"]
    return "\n".join([
        "# The paper's example (section 4) in MuJoCo", "",
        f"Reach of eqs 90-91, T = {run['duration_s']:g} s{_stopped(run, bool(summary.get('feedback_study')))}; "
        f"MuJoCo `{run['integrator']}` at h = {run['timestep_s'] * 1e3:g} ms "
        f"with the DC motors of eqs 9-11; S of eq 96: `{summary['weights']}`; start: {run['start_rule']}.", "",
        *_paper_section(check),
        "## The criteria side by side (the paper has no such comparison)", "",
        *_criteria_table(metrics), "", " ".join(_criteria_sentences(metrics, run)), "",
        *([" ".join(_eq64_sentences(metrics)), ""] if _eq64_sentences(metrics) else []),
        *(extra or []),
        "## Misprints", "",
        *_MISPRINTS, "",
        "`docs/paper-notes.md` gives each with the test that shows it.", "",
        "## Beyond the paper", "",
        "DC motors with inductance and current limits in the loop (eqs 9-12); tip feedback (the gains in the "
        "options column; the paper's scheme is open loop); the extended Jacobian (eqs 13-20) run closed loop; "
        "eq 64 solved exactly beside the paper's sgn iteration, and a regularised variant; campaigns, MCAP logs "
        "and a Gymnasium environment.", "",
    ])

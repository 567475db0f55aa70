"""The energy balance of each criterion in comparison.md: the criteria compared by their losses.

Raw electrical energy does not compare criteria: each starts from its own q̇(0) (the default
start rule), and the kinetic energy it starts with flows back into the supply. The losses
(copper + viscous friction, :mod:`arm4dof.envs.core.energy`) are what the motion costs
whatever it starts from; with ``--start rest`` every criterion starts from q̇ = 0 as well.
"""

from __future__ import annotations

from typing import Any, Mapping

from arm4dof.envs.core.energy import ENERGY_TERMS

__all__ = ["LIMIT_IN_RESIDUAL", "balance_losses_j", "losses_j", "losses_table", "losses_sentence", "saturation_caveat",
           "energy_section"]

_COLUMNS = ENERGY_TERMS  # the table's terms, in the balance's own order

#: Why a saturated run's residual is not discretisation error or losses alone: the clause every report that
#: names such runs gives (comparison.md's energy section and its residual-against-h section).
LIMIT_IN_RESIDUAL = ("while a current is at its limit the residual also holds what a current-limited drive would "
                     "dissipate")


def balance_losses_j(balance: Mapping[str, float]) -> float:
    """Copper + friction loss [J] of an energy balance (:data:`~arm4dof.envs.core.energy.ENERGY_TERMS`)."""
    return balance["copper_loss_j"] + balance["friction_loss_j"]


def losses_j(metrics: Mapping[str, Any]) -> float:
    """Copper + friction loss of a run [J] (from its ``energy_balance``, :func:`balance_losses_j`)."""
    return balance_losses_j(metrics["energy_balance"])


def losses_table(metrics: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """One line per criterion: its losses and every term of its balance [J]."""
    head = "| criterion | losses [J] | " + " | ".join(f"{c.removesuffix('_j').replace('_', ' ')} [J]"
                                                     for c in _COLUMNS) + " |"
    lines = [head, "|---|" + "---|" * (len(_COLUMNS) + 1)]
    for name, m in metrics.items():
        b = m["energy_balance"]
        lines.append(f"| {name} | {losses_j(m):.3f} | " + " | ".join(f"{b[c]:+.4f}" for c in _COLUMNS) + " |")
    return lines


def losses_sentence(metrics: Mapping[str, Mapping[str, Any]]) -> str:
    """Which criterion loses least and most, and which draws least electrical energy, from the numbers."""
    by_loss = sorted(metrics, key=lambda n: losses_j(metrics[n]))
    by_elec = sorted(metrics, key=lambda n: metrics[n]["energy_balance"]["electrical_j"])
    lo, hi, e = by_loss[0], by_loss[-1], by_elec[0]
    ke = {n: -metrics[n]["energy_balance"]["kinetic_j"] for n in metrics}
    text = (f"By losses `{lo}` is the most economical ({losses_j(metrics[lo]):.3f} J) and `{hi}` the most "
            f"wasteful ({losses_j(metrics[hi]):.3f} J).")
    if e != lo and ke[e] > 0:
        net = {n: metrics[n]["energy_balance"]["electrical_j"] + ke[n] for n in metrics}  # with no KE handed back
        cause = "because" if min(net, key=net.get) != e else "while"
        text += (f" `{e}` draws the least electrical energy ({metrics[e]['energy_balance']['electrical_j']:.3f} J) "
                 f"{cause} {ke[e]:.3f} J of kinetic energy it started with flowed back into the supply.")
    return text + saturation_caveat(metrics)


def saturation_caveat(metrics: Mapping[str, Mapping[str, Any]]) -> str:
    """A sentence naming the runs whose drives saturated (``saturated_steps`` > 0), whose losses then leave out
    what a current-limited drive dissipates (their residual holds it): not like for like with the others'.
    Empty when no run saturated."""
    hit = [n for n in metrics if (metrics[n].get("saturated_steps") or 0) > 0]
    if not hit:
        return ""
    runs = ", ".join(f"`{n}` ({metrics[n]['saturated_steps']} saturated steps, residual "
                     f"{metrics[n]['energy_balance']['residual_j']:+.3f} J)" for n in hit)
    one = len(hit) == 1
    return (f" Not like for like: {runs} {'saturates its' if one else 'saturate their'} drives; {LIMIT_IN_RESIDUAL}, "
            f"which {'its' if one else 'their'} losses leave out.")


def energy_section(metrics: Mapping[str, Mapping[str, Any]], start_rule: str, until: str = "T") -> list[str]:
    """The comparison.md section: the balance table, the sentence, and what the terms mean; ``until`` is when
    the runs ended (T, or the last sample of a run cut short)."""
    return ["## Energy balance", "",
            f"Start rule: {start_rule}. Terms in J over the run (ΔKE, ΔPE and Δ½Li² from t = 0 to {until}; the "
            "losses are ∫R i² dt + ∫q̇ᵀD q̇ dt; the residual is electrical minus every other term).", "",
            *losses_table(metrics), "", losses_sentence(metrics), ""]

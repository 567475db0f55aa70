"""The files a training writes in its ``out`` directory, apart from its checkpoints.

:func:`make_out` makes the directory (or names why it cannot), :func:`clear_for_new_run` removes a finished
training's outputs before a new one starts there, :func:`write_curve` replaces ``curve.csv`` (columns
:data:`CURVE_COLUMNS`) and :func:`write_results` writes ``curve.csv``, ``summary.json`` and ``curve.png``, each
atomically (temporary file, then rename). :func:`replot` draws ``curve.png`` of a finished run again.
The checkpoints are :mod:`~arm4dof.experiments.train_checkpoint`'s.
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path
from typing import Any

from arm4dof.envs.logs.outputs import AtomicOutput, check_outputs, write_atomic
from arm4dof.errors import UsageError
from arm4dof.experiments.train_checkpoint import CHECKPOINT, CHECKPOINTS, check_fresh

__all__ = ["CURVE_COLUMNS", "clear_for_new_run", "make_out", "replot", "write_curve", "write_results"]

#: Columns of ``curve.csv``.
CURVE_COLUMNS = ("steps", "wall_s", "final_goal_error_m", "mean_tracking_error_m", "energy_j", "episode_return")


def make_out(out: Path) -> None:
    """Make the output directory ``out``, or :class:`UsageError` naming it (an existing file, say)."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"out (--out) must be a directory, and {out} is a file: give another path")
    check_outputs({}, directories={"--out": out})  # a symlink loop, a dangling link, a file above: named as such
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot make the output directory {out} (--out): {exc.strerror}") from None


def clear_for_new_run(out: Path) -> None:
    """Make ``out`` ready for a new training: refused over an unfinished one or another command's summary.json; a
    finished training's outputs there are removed (they are never left beside a new, unfinished curve)."""
    check_fresh(out)
    summary = out / "summary.json"
    if summary.is_file():
        try:
            ours = "algo" in json.loads(summary.read_text())
        except (OSError, ValueError, TypeError):
            ours = False
        if not ours:
            raise UsageError(f"{out} holds a summary.json that is not a training's: give another --out")
        for name in ("summary.json", "curve.png", "curve.csv", "policy.zip", "vecnormalize.pkl", CHECKPOINT):
            (out / name).unlink(missing_ok=True)
    shutil.rmtree(out / CHECKPOINTS, ignore_errors=True)


def replot(out: Path) -> None:
    """Write ``curve.png`` again from a finished run's ``curve.csv`` and ``summary.json``."""
    with open(out / "curve.csv", newline="") as fh:
        curve = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]
    write_results(out, curve, json.loads((out / "summary.json").read_text()))


def write_curve(out: Path, curve: list[dict[str, float]]) -> None:
    """``curve.csv``: the points so far, replaced atomically (also at every curve point, to watch a training)."""
    with AtomicOutput(out / "curve.csv", "learning curve") as tmp, tmp.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CURVE_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(curve)


def curve_title(summary: dict[str, Any]) -> str:
    """What shaped the curve, from ``summary.json``: algorithm, mode (the base criterion and the residual's scale),
    seed, envs, and the reward weights; the mode alone for a summary written before ``env`` was recorded."""
    env = summary.get("env")
    if env is None:
        return summary["mode"]
    mode = summary["mode"]
    if env.get("base_controller"):
        mode += f" on {env['base_controller']}, residual scale {env['residual_scale_nm']:g} N m"
    w = env["reward_weights"]
    return (f"{summary['algo']} {mode}; seed {summary['seed']}, {summary['n_envs']} envs; reward weights "
            f"{w['tracking_per_m']:g} /m, {w['energy_per_j']:g} /J, effort {w['effort']:g}; "
            f"control period {env['control_period_s'] * 1e3:g} ms")


def write_results(out: Path, curve: list[dict[str, float]], summary: dict[str, Any]) -> None:
    """``curve.csv``, ``curve.png`` and ``summary.json``, each atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    write_curve(out, curve)
    write_atomic(out / "summary.json", json.dumps(summary, indent=2, default=str) + "\n", "summary")
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    steps = [r["steps"] for r in curve]
    a.semilogy(steps, [r["final_goal_error_m"] * 1e3 for r in curve], "o-", label="policy")
    b.plot(steps, [r["energy_j"] for r in curve], "o-", label="policy")
    for name, row in summary["curve_baselines"].items():
        if name == "zero action" and summary["base_controller"]:
            name = f"{name} ({summary['base_controller']} alone)"
        a.axhline(max(row["final_goal_error_m"] * 1e3, 1e-6), ls="--", lw=1, label=name, color=f"C{len(a.lines)}")
        b.axhline(row["energy_j"], ls="--", lw=1, label=name, color=f"C{len(b.lines)}")
    a.set(xlabel="training steps", ylabel=f"final tip error [mm] ({summary['curve_episodes']} random reaches)")
    b.set(xlabel="training steps", ylabel="electrical energy per episode [J]")
    fig.suptitle(curve_title(summary), fontsize=9)
    for ax in (a, b):
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
        ax.legend(fontsize=8)
    fig.tight_layout()
    with AtomicOutput(out / "curve.png", "figure") as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)

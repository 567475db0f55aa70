"""Learning benchmark of issue 14 (not CI): PPO on ``Arm4DOF-v1`` random reaches, direct and residual.

    python benchmarks/bench_learning.py --mode direct --steps 1000000 --out results/learning/direct
    python benchmarks/bench_learning.py --mode residual --steps 400000 --out results/learning/residual
    python benchmarks/bench_learning.py --table results/learning/direct results/learning/residual

Each run prints its learning curve and writes ``curve.csv``, ``curve.png``, ``policy.zip`` and
``summary.json`` (:func:`arm4dof.experiments.train.train`); ``--table`` prints the learning table
from the summaries. One training thread per run, so two runs share 2 cores.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from arm4dof.experiments.cmd_train import env_kwargs
from arm4dof.experiments.train import train
from arm4dof.experiments.train_outputs import replot


def table(dirs: list[Path]) -> str:
    """The learning table (markdown) of the runs in ``dirs``."""
    lines = ["| mode | policy | steps | steps to target | final tip error [mm] (mean / max) | "
             "mean tracking [mm] | energy [J] |", "|---|---|---|---|---|---|---|"]
    for d in dirs:
        s = json.loads((d / "summary.json").read_text())
        rows = {f"{s['algo'].upper()} ({s['train_wall_s'] / 60:.1f} min)": s["policy"], **s["baselines"]}
        for name, r in rows.items():
            learned = name not in s["baselines"]
            lines.append(f"| {s['mode']} | {name} | {s['steps'] if learned else ''} | "
                         f"{(s['steps_to_target'] or 'not reached') if learned else ''} | "
                         f"{r['final_goal_error_m'] * 1e3:.2f} / {r['max_final_goal_error_m'] * 1e3:.2f} | "
                         f"{r['mean_tracking_error_m'] * 1e3:.3f} | {r['energy_j']:.3f} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mode", choices=["direct", "residual"], default="direct")
    p.add_argument("--algo", choices=["ppo", "sac"], default="ppo")
    p.add_argument("--steps", type=int, default=1_000_000)
    p.add_argument("--n-envs", type=int, default=16)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-every", type=int, default=50_000)
    p.add_argument("--out", type=Path, default=Path("results/learning"))
    p.add_argument("--energy-weight", type=float, default=None, help="v1's energy_weight [1/J]")
    p.add_argument("--effort-weight", type=float, default=None, help="v1's effort_weight [-]")
    p.add_argument("--residual-scale-nm", type=float, default=None, help="v1's residual_scale_nm [N m]")
    p.add_argument("--table", type=Path, nargs="+", metavar="DIR", help="print the table of finished runs")
    p.add_argument("--replot", type=Path, nargs="+", metavar="DIR", help="draw curve.png of finished runs again")
    args = p.parse_args()
    if args.replot:
        for d in args.replot:
            replot(d)
        return
    if args.table:
        print(table(args.table))
        return
    s = train(mode=args.mode, algo=args.algo, steps=args.steps, n_envs=args.n_envs, seed=args.seed, out=args.out,
              eval_every=args.eval_every, env_kwargs=env_kwargs(args))
    print(table([args.out]))
    print(f"curve: {args.out / 'curve.png'}  target reached: {s['target_reached']}")


if __name__ == "__main__":
    from anchors import print_anchors  # the same run's anchors: benchmarks/anchors.py

    main()
    print_anchors()

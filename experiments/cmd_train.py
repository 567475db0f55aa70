"""``arm4dof train``: PPO or SAC on ``Arm4DOF-v1`` random reaches, direct or residual (needs the ``[rl]`` extra).

Writes ``curve.csv``, ``curve.png``, ``policy.zip``, ``vecnormalize.pkl`` and ``summary.json`` to
``--out`` (:func:`arm4dof.experiments.train.train`), a checkpoint at every curve point (``--resume``
continues a killed training from it), and prints the final evaluation against the baselines (zero
action, random actions, the velocity controller).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from arm4dof import controllers
from arm4dof.errors import UsageError
from arm4dof.experiments import report
from arm4dof.experiments.argtypes import (add_json_flag, non_negative_float, output_path, positive_float, positive_int,
                                         seed)

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Declare ``arm4dof train [--mode direct|residual] [--algo ppo|sac] [--steps N] [--n-envs N] [--out DIR]``."""
    p = subparsers.add_parser("train", help="train PPO or SAC on Arm4DOF-v1 (needs arm4dof[rl])",
                              description="Train PPO or SAC on Arm4DOF-v1 random reaches on the batched env, "
                                          "write the learning curve (CSV, PNG) and the policy, and evaluate it.")
    p.add_argument("--mode", choices=["direct", "residual"], default="direct",
                   help="direct: the action is the voltages; residual: a torque correction on --base-controller")
    p.add_argument("--base-controller", choices=sorted(controllers.CONTROLLERS), default=None,
                   help="criterion of the residual mode (default velocity); refused with --mode direct")
    p.add_argument("--algo", choices=["ppo", "sac"], default="ppo")
    p.add_argument("--steps", type=positive_int, default=200_000,
                   help="env steps to train at least (default 200000); PPO trains whole rollouts of 256 x "
                        "--n-envs steps, SAC whole batch steps of --n-envs, so it rounds up; the outputs record "
                        "the steps trained")
    p.add_argument("--n-envs", type=positive_int, default=16, help="training envs in one batch (default 16)")
    p.add_argument("--seed", type=seed, default=0,
                   help="seed of the training, 0 .. 2**32 - 1 (default 0)")
    p.add_argument("--threads", type=positive_int, default=1, help="torch and batch threads, 1-64 (default 1)")
    p.add_argument("--eval-every", type=positive_int, default=50_000, metavar="N",
                   help="evaluate the deterministic policy for the curve at the first batch step at or past each "
                        "multiple of N steps (default 50000)")
    p.add_argument("--eval-episodes", type=positive_int, default=64, help="final evaluation reaches (default 64)")
    p.add_argument("--energy-weight", type=non_negative_float, default=None, metavar="W",
                   help="reward weight per joule, at most 1e6 (default: v1's, 50 /J residual, 0 direct)")
    p.add_argument("--effort-weight", type=non_negative_float, default=None, metavar="W",
                   help="reward weight of sum (u / u_max)^2, at most 1e6 (default: v1's, 0.01 direct, 0 residual)")
    p.add_argument("--residual-scale-nm", type=positive_float, default=None, metavar="NM",
                   help="torque of a full residual action per joint [N m] (default: v1's, 10)")
    p.add_argument("--out", type=output_path, default=Path("results/train"), help="output directory")
    p.add_argument("--resume", action="store_true",
                   help="continue the killed training in --out from its last checkpoint to --steps (the same "
                        "other flags; refused for a finished one)")
    add_json_flag(p)
    return p


def env_kwargs(args: argparse.Namespace) -> dict[str, float]:
    """The ``Arm4DOF-v1`` arguments given on the command line (the residual scale only in the residual mode)."""
    out = {k: getattr(args, k) for k in ("energy_weight", "effort_weight") if getattr(args, k) is not None}
    if args.residual_scale_nm is not None:
        if args.mode != "residual":
            raise UsageError("--residual-scale-nm is an option of --mode residual")
        out["residual_scale_nm"] = args.residual_scale_nm
    return out


def run(args: argparse.Namespace) -> int:
    """Train and evaluate; return 0.

    Raises:
        UsageError: Without the ``[rl]`` extra (exit status 2).
    """
    from arm4dof.experiments.train import train

    s = train(mode=args.mode, algo=args.algo, steps=args.steps, n_envs=args.n_envs, seed=args.seed, out=args.out,
              base_controller=args.base_controller, nthread=args.threads, eval_every=args.eval_every,
              eval_episodes=args.eval_episodes, env_kwargs=env_kwargs(args), resume=args.resume)
    if args.json:
        report.print_json(s, getattr(args, "json_out", None))
        return 0
    how = (f"resumed at {s['resumed_from_steps']}, --steps {args.steps}" if s["resumed_from_steps"] is not None
           else f"--steps {args.steps}, rounded up to whole {'rollouts' if args.algo == 'ppo' else 'batch steps'}")
    print(f"{args.algo} {args.mode}: {s['steps']} steps ({how}) in {s['train_wall_s']:.0f} s; outputs in {args.out}")
    for name, row in {"policy": s["policy"], **s["baselines"]}.items():
        print(f"  {name:<20} final tip error {row['final_goal_error_m'] * 1e3:9.3f} mm  "
              f"tracking {row['mean_tracking_error_m'] * 1e3:8.3f} mm  energy {row['energy_j']:8.3f} J")
    return 0

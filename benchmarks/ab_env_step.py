"""The single env's µs per ``step`` against an older checkout's, in one process, episodes interleaved.

    git worktree add /tmp/before 2bc1b96
    python benchmarks/ab_env_step.py --before /tmp/before [--episodes 40]

Two processes run minutes apart on a shared machine can differ by half; here every trial of
the old env is followed by one of this tree's, so both see the same load, and the ratio of
their medians is the figure. Two trials: an episode of 900 zero-voltage steps after
``reset(seed=0)`` (µs per step), and 4000 uniform random-voltage steps with a reset at each
episode's end (env-steps/s, the single-env case of ``bench_env.py``). The old
checkout must predate the ``arm4dof`` namespace (its env is the top-level ``envs.arm_env``,
as at 2bc1b96 and before), so that both import side by side; its dependencies are this
environment's.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np

from bench_env_step import episode_us, random_rate  # this folder is the script's path

def main() -> int:
    """Print both trials' medians for both envs and their ratio."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", type=Path, required=True, help="checkout with the top-level envs/ package")
    parser.add_argument("--episodes", type=int, default=40)
    args = parser.parse_args()
    if not (args.before / "envs" / "arm_env.py").is_file():
        parser.error(f"{args.before} has no envs/arm_env.py: check out a commit before the arm4dof namespace")
    sys.path.insert(0, str(args.before.resolve()))
    from envs.arm_env import Arm4DOFEnv as BeforeEnv  # noqa: PLC0415 - from the other checkout

    from arm4dof.envs.gym.arm_env import Arm4DOFEnv  # noqa: PLC0415

    envs = {"before": BeforeEnv(), "after": Arm4DOFEnv()}
    actions = np.random.default_rng(0).uniform(-48.0, 48.0, (4000, 4))
    trials = {"µs per step, zero voltages": lambda env: episode_us(env),
              "env-steps/s, random voltages": lambda env: random_rate(env, actions)}
    for label, trial in trials.items():
        for env in envs.values():  # compile and warm both
            trial(env)
        got: dict[str, list[float]] = {name: [] for name in envs}
        for _ in range(args.episodes):
            for name, env in envs.items():
                got[name].append(trial(env))
        b, a = got["before"], got["after"]
        print(f"{label}: before median {statistics.median(b):,.1f}, after median {statistics.median(a):,.1f}, "
              f"after / before {statistics.median(a) / statistics.median(b):.2f} ({args.episodes} interleaved trials)")
    return 0


if __name__ == "__main__":
    from anchors import print_anchors  # the same run's anchors: benchmarks/anchors.py

    status = main()
    print_anchors()
    sys.exit(status)

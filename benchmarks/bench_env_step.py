"""Minimum µs per ``step`` of the single Arm4DOF-v0 env, and env-steps/s single and batched.

    python benchmarks/bench_env_step.py [--repeats 7]

The minimum over repeats of 900 zero-voltage steps (episode of 1 s, one reset per repeat) is
the figure least moved by a shared machine's load; the rates are medians of 4000 random-voltage
steps (single) and of 300 steps of 1024 batched envs, with raw ``mj_step`` in the same run.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import timeit

import gymnasium as gym
import mujoco
import numpy as np

import arm4dof  # noqa: F401 - registers Arm4DOF-v0
from arm4dof.envs.gym.batched import BatchedArm4DOFEnv


def main() -> int:
    """Print the three figures and raw mj_step beside them."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    env = gym.make("arm4dof:Arm4DOF-v0").unwrapped
    zero = np.zeros(4)

    def episode() -> None:
        env.reset(seed=0)
        for _ in range(900):
            env.step(zero)

    episode()
    step_us = min(timeit.repeat(episode, number=1, repeat=args.repeats)) / 900 * 1e6
    actions = np.random.default_rng(0).uniform(-48.0, 48.0, (4000, 4))

    def single_rate() -> float:
        env.reset(seed=1)
        start = time.perf_counter()
        for a in actions:
            if env.step(a)[3]:
                env.reset()
        return len(actions) / (time.perf_counter() - start)

    vec = BatchedArm4DOFEnv(1024, nthread=2)
    vec.reset(seed=0)
    zeros = np.zeros((1024, 4))

    def batched_rate() -> float:
        start = time.perf_counter()
        for _ in range(300):
            vec.step(zeros)
        return 300 * 1024 / (time.perf_counter() - start)

    data = mujoco.MjData(env.model)

    def raw_rate() -> float:
        start = time.perf_counter()
        for _ in range(20000):
            mujoco.mj_step(env.model, data)
        return 20000 / (time.perf_counter() - start)

    rates = {name: statistics.median(f() for _ in range(3))
             for name, f in (("single", single_rate), ("batched N=1024", batched_rate), ("raw mj_step", raw_rate))}
    print(f"single env: min {step_us:.1f} µs per step over {args.repeats} repeats of 900 steps")
    for name, rate in rates.items():
        print(f"{name:<16} {rate:12,.0f} steps/s (median of 3)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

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

import gymnasium as gym
import mujoco
import numpy as np

import arm4dof  # noqa: F401 - registers Arm4DOF-v0
from arm4dof.envs.gym.batched import BatchedArm4DOFEnv


STEPS = 900  # per zero-voltage episode


def episode_us(env) -> float:
    """µs per step of one episode of zero voltages after ``reset(seed=0)``."""
    zero = np.zeros(4)
    env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(STEPS):
        env.step(zero)
    return (time.perf_counter() - start) / STEPS * 1e6


def random_rate(env, actions: np.ndarray) -> float:
    """Env-steps/s over ``actions``, resetting when an episode ends."""
    env.reset(seed=1)
    start = time.perf_counter()
    for a in actions:
        if env.step(a)[3]:
            env.reset()
    return len(actions) / (time.perf_counter() - start)


def main() -> int:
    """Print the three figures and raw mj_step beside them."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    env = gym.make("arm4dof:Arm4DOF-v0").unwrapped
    episode_us(env)
    step_us = min(episode_us(env) for _ in range(args.repeats))
    actions = np.random.default_rng(0).uniform(-48.0, 48.0, (4000, 4))

    def single_rate() -> float:
        return random_rate(env, actions)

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
    from anchors import print_anchors  # the same run's anchors: benchmarks/anchors.py

    status = main()
    print_anchors()
    sys.exit(status)

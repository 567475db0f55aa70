"""The start noise's generators (``start.SeededGenerators``): made from their seeds when first read, with the
streams of generators made at once, and never made by a rollout whose start noise is zero."""

from __future__ import annotations

import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.controllers.robot import Robot
from arm4dof.envs.core import BatchStepper, ReachTask, Rollout, StartNoise
from arm4dof.envs.core import start as start_module
from arm4dof.envs.core.start import SeededGenerators

B = 4


@pytest.fixture(scope="module")
def robot():
    return Robot(load_model())


def rollout(robot, noise, **kwargs):
    stepper = BatchStepper(robot.model, B, nthread=1, robot=robot)
    task = ReachTask(timestep_s=robot.model.opt.timestep, batch_size=B)
    return Rollout(stepper, task, controllers.make("velocity", robot), noise=noise, **kwargs)


def test_each_generator_has_its_seeds_stream_whenever_it_is_read():
    gens = SeededGenerators([7, 3, 11])
    assert len(gens) == 3
    late = gens[2].standard_normal(5)  # read out of order
    assert np.array_equal(late, np.random.default_rng(11).standard_normal(5))
    assert np.array_equal(gens[-3].standard_normal(2), np.random.default_rng(7).standard_normal(2))
    assert gens[np.int64(1)] is gens[1]
    mine = np.random.default_rng(99)
    gens[0] = mine
    assert gens[0] is mine
    with pytest.raises(IndexError):
        gens[3]
    with pytest.raises(TypeError):
        gens[0.5]


def test_a_noisy_start_is_that_of_generators_made_at_once(robot):
    noise = StartNoise(q_rad=0.05, qd_rad_s=0.2)
    seeds = [5, 6, 7, 8]
    lazy = rollout(robot, noise, seeds=seeds)
    eager = rollout(robot, noise, rngs=[np.random.default_rng(s) for s in seeds])
    lazy.start()
    eager.start()
    for name in ("qpos", "qvel"):
        assert np.array_equal(lazy.stepper.fields[name], eager.stepper.fields[name])
    assert not np.array_equal(lazy.stepper.fields["qpos"][0], lazy.stepper.fields["qpos"][1])


def test_a_start_without_noise_makes_no_generator(robot, monkeypatch):
    made = []
    real = np.random.default_rng
    monkeypatch.setattr(start_module.np.random, "default_rng", lambda *a: made.append(a) or real(*a))
    run = rollout(robot, StartNoise())
    run.start()
    run.start([1, 2])
    assert made == []


@pytest.mark.parametrize("seed, error", [(-1, ValueError), (np.int64(-3), ValueError), (1.5, TypeError),
                                         ("7", TypeError)])
def test_a_seed_default_rng_refuses_raises_when_the_rollout_is_made(robot, seed, error):
    """As with generators made at once: the error is the construction's, even when the start has no noise."""
    with pytest.raises(error):
        rollout(robot, StartNoise(), seeds=[0, 1, seed, 3])


def test_seeds_default_rng_takes_beyond_integers_keep_their_streams():
    """A SeedSequence, a list of integers and a Generator (taken as it is) stand for themselves, as in
    default_rng; True is the integer 1."""
    own = np.random.default_rng(4)
    gens = SeededGenerators([np.random.SeedSequence(9), [1, 2], own, True, 2**70])
    assert gens[2] is own
    for i, seed in enumerate([np.random.SeedSequence(9), [1, 2], None, 1, 2**70]):
        if seed is not None:
            assert np.array_equal(gens[i].standard_normal(3), np.random.default_rng(seed).standard_normal(3))

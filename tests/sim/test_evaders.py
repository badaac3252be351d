"""Evader policies: a mix of them in one batch plays each environment as its own evader would."""

import numpy as np
import pytest

from sharkswarm.sim.evaders import EvaderMix, FleeEvader, LearnedEvader, RandomEvader
from sharkswarm.sim.pursuers import Intercept
from sharkswarm.sim.world import PoolWorld, WorldConfig


def _positions(evader, seeds, steps=20):
    world = PoolWorld(WorldConfig(), batch_size=len(seeds), evader=evader)
    obs, pursuer = world.reset(seeds), Intercept()
    for _ in range(steps):
        obs = world.step(pursuer.act(obs)).obs
    return world.state.pos


def test_a_mix_plays_every_environment_as_its_own_evader_alone_would():
    seeds = np.arange(6)
    assignment = np.array([2, 0, 1, 1, 0, 2])
    mixed = _positions(EvaderMix([FleeEvader(), RandomEvader(), LearnedEvader()], assignment), seeds)
    for k, make in enumerate((FleeEvader, RandomEvader, LearnedEvader)):
        rows = np.flatnonzero(assignment == k)
        np.testing.assert_allclose(mixed[rows], _positions(make(), seeds[rows]), atol=1e-9)


def test_a_mix_names_a_bad_assignment():
    with pytest.raises(ValueError, match="assignment"):
        EvaderMix([RandomEvader()], [0, 1])
    mix = EvaderMix([RandomEvader(), FleeEvader()], [0, 1])
    with pytest.raises(ValueError, match="batch has 3"):
        PoolWorld(WorldConfig(), batch_size=3, evader=mix).reset(np.arange(3))

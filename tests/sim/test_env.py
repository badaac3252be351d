"""The PettingZoo wrapper passes PettingZoo's own API and seed tests."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from sharkswarm.sim.env import PoolPursuitEnv


def test_parallel_api():
    parallel_api_test(PoolPursuitEnv(), num_cycles=150)


def test_parallel_api_four_pursuers_random_evader():
    parallel_api_test(PoolPursuitEnv(n_pursuers=4, evader="random"), num_cycles=60)


def test_parallel_api_learned_evader():
    env = PoolPursuitEnv(evader="learned")
    parallel_api_test(env, num_cycles=40)
    assert env.world.evader.name == "learned"


def test_parallel_seed():
    parallel_seed_test(PoolPursuitEnv)


def test_reset_seed_reproduces_the_episode():
    env = PoolPursuitEnv()
    first, _ = env.reset(seed=3)
    again, _ = env.reset(seed=3)
    other, _ = env.reset(seed=4)
    assert all(np.array_equal(first[a], again[a]) for a in first)
    assert not np.array_equal(first["pursuer_0"], other["pursuer_0"])


def test_missing_actions_and_unknown_evader():
    env = PoolPursuitEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="pursuer_1"):
        env.step({"pursuer_0": np.zeros(2)})
    with pytest.raises(ValueError, match="unknown evader"):
        PoolPursuitEnv(evader="ddpg")

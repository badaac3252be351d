"""Observation layouts: world-v1 as documented, ego-v2 in the pursuer's body frame, the evader's own."""

import numpy as np
import pytest

from sharkswarm.sim.observation import (EGO_V2, EVADER_OBS_DIM, WORLD_V1, evader_observations, observation_fields,
                                        pursuer_observations)
from sharkswarm.sim.world import PoolWorld, WorldConfig


def scene(seed=0, batch=5, robots=4):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-1.8, 1.8, (batch, robots, 2)), rng.normal(0, 0.2, (batch, robots, 2)),
            rng.uniform(-np.pi, np.pi, (batch, robots)))


def rotate(pos, vel, heading, angle):
    c, s = np.cos(angle), np.sin(angle)
    r = np.array([[c, -s], [s, c]])
    return pos @ r.T, vel @ r.T, heading + angle


def test_ego_layout_by_hand():
    # pursuer 0 at the origin facing +y; the evader 1 m ahead; pursuer 1 ahead and to its right
    pos = np.array([[[0.0, 0.0], [1.0, 1.0], [0.0, 1.0]]])
    vel = np.array([[[0.0, 0.2], [0.0, 0.0], [0.3, 0.0]]])
    heading = np.array([[np.pi / 2, 0.0, 0.0]])
    obs = pursuer_observations(pos, vel, heading, 2, EGO_V2)[0, 0]
    named = dict(zip(observation_fields(2, EGO_V2), obs))
    assert named["v_forward"] == pytest.approx(0.2) and named["v_left"] == pytest.approx(0.0, abs=1e-12)
    assert named["evader_forward"] == pytest.approx(1.0) and named["evader_left"] == pytest.approx(0, abs=1e-12)
    assert named["evader_v_left"] == pytest.approx(-0.3)  # the evader swims +x: to the pursuer's right
    assert named["evader_sin_relative_heading"] == pytest.approx(-1.0)
    assert named["teammate_forward[0]"] == pytest.approx(1.0) and named["teammate_left[0]"] == pytest.approx(-1.0)
    assert named["teammate_dv_forward[0]"] == pytest.approx(-0.2)


def test_ego_relative_features_do_not_change_when_the_pool_turns():
    pos, vel, heading = scene()
    ego = pursuer_observations(pos, vel, heading, 3, EGO_V2)
    turned = pursuer_observations(*rotate(pos, vel, heading, 0.7), 3, EGO_V2)
    relative = np.r_[4:11, 13:ego.shape[-1]]  # everything but the pool-frame pose and the evader's position
    assert np.allclose(ego[..., relative], turned[..., relative])
    world = pursuer_observations(pos, vel, heading, 3, WORLD_V1)
    assert np.allclose(world[..., 8], ego[..., 8])  # the distance is the same in both
    assert not np.allclose(world[..., 6:8], ego[..., 6:8])


def test_evader_observation_nearest_first_and_invariant():
    pos, vel, heading = scene(seed=1, robots=5)
    obs = evader_observations(pos, vel, heading, 4)
    assert obs.shape == (5, EVADER_OBS_DIM)
    gaps = np.sort(np.linalg.norm(pos[:, :4] - pos[:, 4:], axis=-1), axis=1)
    assert np.allclose(obs[:, 8], gaps[:, 0]) and np.allclose(obs[:, 13], gaps[:, 1])
    turned = evader_observations(*rotate(pos, vel, heading, -1.2), 4)
    assert np.allclose(obs[:, 4:], turned[:, 4:])


def test_world_builds_the_configured_layout_and_rejects_unknown_ones():
    config = WorldConfig(observation=EGO_V2)
    world = PoolWorld(config, 2)
    obs = world.reset([0, 1])
    s = world.state
    assert np.array_equal(obs, pursuer_observations(s.pos, s.vel, s.heading, 2, EGO_V2))
    assert np.array_equal(world.observe(WORLD_V1), pursuer_observations(s.pos, s.vel, s.heading, 2, WORLD_V1))
    with pytest.raises(ValueError, match="world config.observation: must be one of 'world-v1', 'ego-v2', got 'ego-v3'"):
        WorldConfig(observation="ego-v3")

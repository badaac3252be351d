"""The game: capture, every reward term, observations, group reset, determinism, bad input."""

import dataclasses
import math

import numpy as np
import pytest

from sharkswarm.sim.evaders import FleeEvader, RandomEvader
from sharkswarm.sim.observation import observation_dim, observation_fields, pursuer_observations, teammate_block
from sharkswarm.sim.pursuers import Intercept, PurePursuit
from sharkswarm.sim.reward import boundary_distance, pursuer_rewards, safety_penalty
from sharkswarm.sim.world import PoolWorld, WorldConfig, WorldState


def state_of(pos, heading):
    pos = np.asarray(pos, dtype=float)[None]
    heading = np.asarray(heading, dtype=float)[None]
    zeros = np.zeros(heading.shape)
    return WorldState(pos=pos, heading=heading, speed=zeros.copy(), yaw_rate=zeros.copy(), vel=np.zeros(pos.shape))


class StillEvader:
    """Keeps the tail at rest (tests)."""

    def reset(self, batch_size, seeds, config):
        pass

    def act(self, world):
        return np.tile([-2.0, 0.0], (world.batch_size, 1))


def test_capture_ends_the_episode_with_the_capture_reward():
    world = PoolWorld(WorldConfig(), evader=StillEvader())
    # Pursuer 0 faces the still evader 0.5 m away; pursuer 1 far away and still.
    world.reset(seeds=[0], state=state_of([[0.5, 0.0], [-1.5, -1.5], [0.0, 0.0]], [math.pi, 0.0, 0.0]))
    actions = np.array([[[2.0, 0.0], [-2.0, 0.0]]])
    for _ in range(10):
        result = world.step(actions)
        if result.done[0]:
            break
    assert result.terminated[0] and not result.truncated[0]
    gap = np.linalg.norm(world.state.pos[0, 0] - world.state.pos[0, 2])
    assert 0.3 - 0.2 * 0.05 <= gap < 0.3  # detected within one 50 ms sub-step
    assert result.terms["capture"][0].tolist() == [12.0, 0.0]  # capturer credit by default
    # Travel 0.2 m from rest: 0.2 (t − τ(1 − e^(−t/τ))) = 0.2  →  t ≈ 1.4 s
    assert world.capture_time[0] == pytest.approx(1.4, abs=0.1)
    frozen = world.state.pos.copy()
    after = world.step(actions)
    np.testing.assert_array_equal(world.state.pos, frozen)
    assert after.reward[0].tolist() == [0.0, 0.0]


def test_team_capture_credit():
    cfg = WorldConfig(capture_credit="team")
    world = PoolWorld(cfg, evader=StillEvader())
    world.reset(seeds=[0], state=state_of([[0.32, 0.0], [-1.5, -1.5], [0.0, 0.0]], [math.pi, 0.0, 0.0]))
    result = world.step(np.array([[[2.0, 0.0], [-2.0, 0.0]]]))
    assert result.terminated[0]
    assert result.terms["capture"][0].tolist() == [12.0, 12.0]


def test_horizon_truncates():
    world = PoolWorld(WorldConfig(horizon=3), evader=StillEvader())
    world.reset(seeds=[0], state=state_of([[1.5, 1.5], [-1.5, -1.5], [0.0, 0.0]], [0.0, 0.0, 0.0]))
    still = np.array([[[-2.0, 0.0], [-2.0, 0.0]]])
    flags = [world.step(still).truncated[0] for _ in range(3)]
    assert flags == [False, False, True] and not world.captured[0]


def test_reward_terms_against_hand_computed_values():
    pursuers = np.array([[[1.9, 0.0], [1.5, 1.5], [0.0, -2.0], [0.5, 0.0]]])
    evader = np.array([[0.0, 0.0]])
    credit = np.array([[0.0, 0.0, 0.0, 1.0]])
    terms = pursuer_rewards(pursuers, evader, credit)
    np.testing.assert_allclose(terms["distance"][0], [-0.35 * 1.9, -0.35 * math.hypot(1.5, 1.5), -0.7, -0.175])
    # Chebyshev |d|: 1.9 → 80·0.05 = 4; 1.5 → 0; 2.0 → e^0 = 1; 0.5 → 0.
    np.testing.assert_allclose(terms["safety"][0], [-4.0, 0.0, -1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(terms["capture"][0], [0, 0, 0, 12.0])
    np.testing.assert_allclose(terms["encirclement"], 0.0)  # off by default (the paper's reward)
    np.testing.assert_allclose(terms["total"], terms["capture"] + terms["distance"] + terms["safety"])
    euclid = pursuer_rewards(pursuers, evader, credit, metric="euclidean")
    # Euclidean |d| of (1.5, 1.5) = 2.1213 → min(e^(2·2.1213 − 4), 12) = e^0.2426
    assert euclid["safety"][0, 1] == pytest.approx(-math.exp(2 * math.hypot(1.5, 1.5) - 4))
    # "nearest": every pursuer is charged the team's closest distance (0.5 m here), nothing else changes
    nearest = pursuer_rewards(pursuers, evader, credit, distance_reward="nearest")
    np.testing.assert_allclose(nearest["distance"][0], [-0.175] * 4)
    np.testing.assert_allclose(nearest["safety"], terms["safety"])
    with pytest.raises(ValueError, match="distance_reward"):
        pursuer_rewards(pursuers, evader, credit, distance_reward="mean")


def test_encirclement_term_and_the_lead_point_of_the_distance_term():
    evader = np.zeros((3, 2))
    pursuers = np.array([[[1.0, 0.0], [-0.5, 0.0]],    # opposite sides: bearings cancel
                         [[1.0, 0.0], [0.3, 0.0]],     # both to the east
                         [[1.0, 0.0], [0.0, 2.0]]])    # 90° apart: ‖(u1 + u2) / 2‖ = 1/√2
    terms = pursuer_rewards(pursuers, evader, np.zeros((3, 2)), encirclement_weight=0.4)
    np.testing.assert_allclose(terms["encirclement"], [[0.0, 0.0], [-0.4, -0.4], [-0.4 / math.sqrt(2)] * 2],
                               atol=1e-12)
    np.testing.assert_allclose(terms["total"], terms["capture"] + terms["distance"] + terms["safety"]
                               + terms["encirclement"])
    ahead = pursuer_rewards(pursuers, evader, np.zeros((3, 2)), distance_target=np.array([[1.0, 0.0]] * 3))
    np.testing.assert_allclose(ahead["distance"], [[0.0, -0.35 * 1.5], [0.0, -0.35 * 0.7], [0.0, -0.35 * math.sqrt(5)]])
    world = PoolWorld(WorldConfig(encirclement_weight=0.4))
    world.reset(seeds=[3])
    result = world.step(np.zeros((1, 2, 2)))
    assert result.terms["encirclement"][0, 0] == result.terms["encirclement"][0, 1] < 0  # one value per team


def test_safety_penalty_pieces():
    d = np.array([0.0, 1.849, 1.85, 1.9, 1.999, 2.0, 3.0, 10.0])
    np.testing.assert_allclose(safety_penalty(d), [0, 0, 0, 4.0, 80 * 0.149, 1.0, math.e**2, 12.0])
    np.testing.assert_allclose(boundary_distance(np.array([[1.0, -1.5]])), [1.5])
    with pytest.raises(ValueError, match="manhattan"):
        boundary_distance(np.zeros((1, 2)), "manhattan")


def test_observation_layout():
    pos = np.array([[[0.0, 0.0], [1.0, 0.5], [-1.0, 2.0], [0.6, 0.8]]])  # 3 pursuers + evader
    vel = np.array([[[0.1, 0.0], [0.0, 0.2], [0.0, 0.0], [-0.3, 0.0]]])
    heading = np.array([[0.0, math.pi / 2, math.pi, -math.pi / 2]])
    obs = pursuer_observations(pos, vel, heading, 3)
    assert obs.shape == (1, 3, observation_dim(3)) == (1, 3, 23)
    assert len(observation_fields(3)) == 23
    o = obs[0, 1]
    np.testing.assert_allclose(o[:6], [1.0, 0.5, 0.0, 1.0, 0.0, 0.2], atol=1e-12)
    np.testing.assert_allclose(o[6:15], [-0.4, 0.3, 0.5, -0.3, 0.0, 0.6, 0.8, 0.0, -1.0], atol=1e-12)
    mates = teammate_block(obs)[0, 1]  # pursuers 0 and 2 seen from pursuer 1
    np.testing.assert_allclose(mates, [[-1.0, -0.5, 0.1, -0.2], [-2.0, 1.5, 0.0, -0.2]], atol=1e-12)


def test_initial_states_respect_the_start_distance():
    cfg = WorldConfig(n_pursuers=6)
    state = PoolWorld(cfg, batch_size=1).sample_initial_state(np.arange(500))
    gaps = np.linalg.norm(state.pos[:, :-1] - state.pos[:, -1:], axis=-1)
    assert gaps.min() >= 1.0
    assert np.abs(state.pos).max() <= 2.0 - cfg.start_margin


def test_group_reset_starts_every_environment_from_one_state():
    world = PoolWorld(WorldConfig(), batch_size=5, evader=RandomEvader())
    start = world.sample_initial_state([42])
    obs = world.reset(seeds=np.arange(5), state=start)
    assert np.all(obs == obs[:1])
    for _ in range(5):
        obs = world.step(np.zeros((5, 2, 2))).obs
    # Same start, same pursuer actions; the random evader's streams differ per environment.
    assert not np.allclose(world.state.pos[0], world.state.pos[1])


def _trajectory(seeds, n=2, evader=RandomEvader, steps=30):
    cfg = WorldConfig(n_pursuers=n, process_noise=True,
                      pursuer_profile=dataclasses.replace(WorldConfig().pursuer_profile, speed_noise=0.02,
                                                          yaw_noise=0.1))
    world = PoolWorld(cfg, batch_size=len(seeds), evader=evader())
    obs = world.reset(seeds=np.asarray(seeds, dtype=np.uint64))
    out = []
    policy = PurePursuit()
    for _ in range(steps):
        obs = world.step(policy.act(obs)).obs
        out.append(world.state.pos.copy())
    return np.stack(out)


def test_seeded_episodes_are_bit_identical_and_independent_of_the_batch():
    a = _trajectory([7, 8, 9])
    b = _trajectory([7, 8, 9])
    assert np.array_equal(a, b)
    alone = _trajectory([8])
    assert np.array_equal(alone[:, 0], a[:, 1])
    assert not np.array_equal(a[:, 0], a[:, 1])


def test_heuristic_pursuers_catch_the_random_evader():
    cfg = WorldConfig()
    for policy in (PurePursuit(), Intercept()):
        world = PoolWorld(cfg, batch_size=100, evader=RandomEvader())
        obs = world.reset(seeds=np.arange(100))
        while not world.done.all():
            obs = world.step(policy.act(obs)).obs
        assert world.captured.mean() >= 0.9


def test_flee_evader_outruns_a_lone_straight_chaser():
    # The flee evader is faster (0.3 vs 0.2 m/s): one pure-pursuit pursuer should rarely catch it.
    world = PoolWorld(WorldConfig(), batch_size=50, evader=FleeEvader())
    obs = world.reset(seeds=np.arange(50))
    still = np.array([-2.0, 0.0])
    while not world.done.all():
        act = PurePursuit().act(obs)
        act[:, 1] = still
        obs = world.step(act).obs
    assert world.captured.mean() < 0.3


@pytest.mark.parametrize("actions,match", [
    (np.zeros((1, 3, 2)), "shape"),
    (np.full((1, 2, 2), np.nan), "NaN"),
    (np.full((1, 2, 2), np.inf), "NaN or infinite"),
])
def test_bad_actions_are_refused(actions, match):
    world = PoolWorld(WorldConfig())
    world.reset(seeds=[0])
    with pytest.raises(ValueError, match=match):
        world.step(actions)


@pytest.mark.parametrize("kwargs,match", [
    ({"n_pursuers": 1}, "n_pursuers"), ({"n_pursuers": 7}, "n_pursuers"), ({"dt": 0.0}, "dt"),
    ({"capture_credit": "all"}, "capture_credit"), ({"distance_reward": "mean"}, "distance_reward"), ({"half_size": 0.5}, "start distance"),
    ({"encirclement_weight": -0.1}, "encirclement_weight"), ({"distance_lead": -1.0}, "distance_lead"), ({"encirclement_weight": float("nan")}, "encirclement_weight"),
])
def test_bad_configs_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        WorldConfig(**kwargs)


@pytest.mark.parametrize("field, value", [
    ("n_pursuers", 7), ("n_pursuers", 2.0), ("half_size", 0.0), ("dt", -0.5), ("substeps", 0), ("horizon", 0),
    ("capture_radius", float("inf")), ("capture_credit", "all"), ("boundary_metric", "manhattan"),
    ("boundary_weight", -1.0), ("distance_reward", "mean"), ("encirclement_weight", "high"), ("distance_lead", -1.0),
    ("pursuer_profile", {"max_speed": 0.0}), ("evader_profile", "fast"), ("process_noise", 1),
    ("observation", "ego-v3"), ("start", "ring"), ("tracker", {"dropout": 1.0}), ("contact", "yes"),
])
def test_a_bad_value_of_each_field_is_refused_naming_it(field, value):
    with pytest.raises(ValueError) as err:
        WorldConfig(**{field: value})
    assert str(err.value).startswith(f"world config.{field}")


def test_stepping_before_reset_is_an_error():
    with pytest.raises(RuntimeError, match="reset"):
        PoolWorld(WorldConfig()).step(np.zeros((1, 2, 2)))


def test_config_round_trip():
    cfg = WorldConfig(n_pursuers=4, horizon=25)
    assert WorldConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="horizn"):
        WorldConfig.from_dict({"horizn": 3})


def test_capture_time_counts_from_the_episode_start_when_driven_by_commands():
    """The mock radio drives the world by advance() alone; the capture time must still be episode time."""
    world = PoolWorld(WorldConfig(), evader=StillEvader())
    world.reset(seeds=[0], state=state_of([[1.0, 0.0], [-1.5, -1.5], [0.0, 0.0]], [math.pi, 0.0, 0.0]))
    swim = np.array([[[2.0, 0.0], [0.0, 0.0], [0.0, 0.0]]])  # pursuer 0 at full beat, the others still
    for _ in range(200):
        world.advance(swim, 1 / 20)
        if world.captured[0]:
            break
    # 0.7 m from rest at 0.2 m/s with τ_v = 0.5 s: 0.2 (t − 0.5 (1 − e^(−t/0.5))) = 0.7 → t ≈ 4.0 s
    assert world.capture_time[0] == pytest.approx(4.0, abs=0.1)


def test_nearest_distance_reward_charges_both_pursuers_the_closer_ones_distance():
    start = state_of([[1.0, 0.0], [-1.5, -1.5], [0.0, 0.0]], [0.0, 0.0, 0.0])
    rewards = {}
    for reading in ("own", "nearest"):
        world = PoolWorld(WorldConfig(distance_reward=reading), evader=StillEvader())
        world.reset(seeds=[0], state=start)
        rewards[reading] = world.step(np.zeros((1, 2, 2))).terms["distance"][0]
    distance = -0.35 * np.linalg.norm(world.state.pos[0, :2] - world.state.pos[0, 2], axis=-1)
    np.testing.assert_allclose(rewards["own"], distance)
    np.testing.assert_allclose(rewards["nearest"], [distance.max()] * 2)


def test_distance_lead_measures_to_the_evaders_point_ahead_held_in_the_pool():
    world = PoolWorld(WorldConfig(distance_lead=3.0))
    world.reset(seeds=[4])
    for _ in range(4):  # under way, so that the evader has a velocity
        result = world.step(np.zeros((1, 2, 2)))
    s = world.state
    aim = np.clip(s.pos[0, -1] + 3.0 * s.vel[0, -1], -2.0, 2.0)
    assert np.linalg.norm(s.vel[0, -1]) > 0.05
    np.testing.assert_allclose(result.terms["distance"][0], -0.35 * np.linalg.norm(s.pos[0, :2] - aim, axis=-1))

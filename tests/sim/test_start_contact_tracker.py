"""Start layouts, body contact and the tracker degradation of the pursuers' observations."""

import math

import numpy as np
import pytest

from sharkswarm.sim.motion import separate_bodies
from sharkswarm.sim.observation import pursuer_observations
from sharkswarm.sim.pursuers import Intercept
from sharkswarm.sim.tracker_noise import MOCK_HIL, TrackerNoise
from sharkswarm.sim.world import START_LAYOUTS, PoolWorld, WorldConfig, WorldState

LIM = 2.0 - WorldConfig.start_margin


def _starts(start, n, seeds):
    return PoolWorld(WorldConfig(n_pursuers=n, start=start), batch_size=len(seeds)).sample_initial_state(seeds)


@pytest.mark.parametrize("start", START_LAYOUTS)
@pytest.mark.parametrize("n", [2, 6])
def test_every_layout_is_seeded_batch_independent_and_keeps_the_start_distance(start, n):
    seeds = np.arange(40, 100)
    s = _starts(start, n, seeds)
    alone = _starts(start, n, seeds[7:8])
    np.testing.assert_array_equal(alone.pos[0], s.pos[7])
    np.testing.assert_array_equal(alone.heading[0], s.heading[7])
    assert (np.linalg.norm(s.pos[:, :n] - s.pos[:, n:], axis=-1) >= WorldConfig.min_start_distance).all()
    assert (np.abs(s.pos) <= LIM + 1e-12).all() and (np.abs(s.heading) <= math.pi).all()
    assert not s.speed.any() and not s.vel.any()


def test_the_uniform_layout_is_the_default_start():
    seeds = np.arange(30)
    default = PoolWorld(WorldConfig(), batch_size=30).sample_initial_state(seeds)
    uniform = _starts("uniform", 2, seeds)
    np.testing.assert_array_equal(default.pos, uniform.pos)
    # The default start is the one drawn before layouts existed (seeds 0–29, computed on that code).
    assert default.pos[0, 0].tolist() == [-0.5870924016583724, -1.1088492557370784]
    assert default.pos.sum() == pytest.approx(17.272560178163054, rel=0, abs=1e-12)


def test_lineup_puts_the_pursuers_along_one_wall_facing_in_and_the_evader_in_the_far_half():
    s = _starts("lineup", 3, np.arange(200))
    walls = set()
    for pos, heading in zip(s.pos, s.heading):
        axis = int(np.argmax(np.abs(pos[0])))
        side = np.sign(pos[0, axis])
        np.testing.assert_allclose(pos[:3, axis], side * LIM)  # all on that wall
        np.testing.assert_allclose(np.sort(pos[:3, 1 - axis]), [-2 * LIM / 3, 0.0, 2 * LIM / 3], atol=1e-12)
        inward = np.zeros(2)
        inward[axis] = -side
        np.testing.assert_allclose(np.stack([np.cos(heading[:3]), np.sin(heading[:3])], -1), [inward] * 3, atol=1e-12)
        assert side * pos[3, axis] <= 0  # the evader in the far half
        walls.add((axis, side))
    assert len(walls) == 4


def test_corners_and_centre():
    s = _starts("corners", 4, np.arange(50))
    for pos in s.pos:
        np.testing.assert_allclose(np.abs(pos[:4]), LIM)
        assert len({tuple(p) for p in np.sign(pos[:4])}) == 4  # distinct corners
    heading = s.heading[:, :4]
    np.testing.assert_allclose(np.stack([np.cos(heading), np.sin(heading)], -1) * math.sqrt(2) * LIM, -s.pos[:, :4],
                               atol=1e-12)  # facing the centre
    s = _starts("centre", 5, np.arange(50))
    assert not s.pos[:, 5].any()
    np.testing.assert_allclose(np.abs(s.pos[:, :5]).max(axis=-1), LIM)  # on the margin's square
    bearing = np.sort(np.mod(np.arctan2(s.pos[:, :5, 1], s.pos[:, :5, 0]), 2 * math.pi), axis=1)
    np.testing.assert_allclose(np.diff(bearing, axis=1), 2 * math.pi / 5, atol=1e-9)  # evenly spread


def test_bad_layout_and_tracker_fields_are_named():
    with pytest.raises(ValueError, match="world config.start: must be one of"):
        WorldConfig(start="ring")
    with pytest.raises(ValueError, match="world config.contact: expected true or false"):
        WorldConfig(contact=1)
    with pytest.raises(ValueError, match="dropout"):
        TrackerNoise(dropout=1.0)
    with pytest.raises(ValueError, match="latency_steps"):
        TrackerNoise(latency_steps=-1)
    with pytest.raises(ValueError, match="world config.tracker.heading_std: expected a number"):
        WorldConfig.from_dict({"tracker": {"heading_std": "x"}})
    assert WorldConfig.from_dict(WorldConfig(tracker=MOCK_HIL).to_dict()) == WorldConfig(tracker=MOCK_HIL)


@pytest.mark.parametrize("field, value", [("position_std", -0.001), ("heading_std", float("nan")), ("dropout", 1.0),
                                         ("dropout", -0.1), ("latency_steps", -1), ("latency_steps", 1.0)])
def test_a_bad_tracker_noise_field_is_refused_naming_it(field, value):
    with pytest.raises(ValueError, match=f"^tracker noise.{field}: "):
        TrackerNoise(**{field: value})


# ---- contact --------------------------------------------------------------------------------
def _head_on(contact):
    """Two pursuers swim at each other along y = 0 at full speed; the evader far away, still."""
    world = PoolWorld(WorldConfig(contact=contact), batch_size=1, evader=StillEvader())
    zeros = np.zeros((1, 3))
    world.reset([0], state=WorldState(pos=np.array([[[-0.6, 0.0], [0.6, 0.0], [-1.5, 1.5]]]),
                                      heading=np.array([[0.0, math.pi, 0.0]]), speed=zeros.copy(),
                                      yaw_rate=zeros.copy(), vel=np.zeros((1, 3, 2))))
    gaps = []
    for _ in range(12):
        world.step(np.array([[[2.0, 0.0], [2.0, 0.0]]]))
        gaps.append(np.linalg.norm(world.state.pos[0, 0] - world.state.pos[0, 1]))
    return world, np.array(gaps)


class StillEvader:
    def reset(self, batch_size, seeds, config):
        pass

    def act(self, world):
        return np.tile([-2.0, 0.0], (world.state.pos.shape[0], 1))


def test_pursuers_cannot_pass_through_each_other_with_contact_on():
    world, gaps = _head_on(True)
    width = world.config.pursuer_profile.body_width
    assert gaps.min() >= width - 1e-9 and gaps[-1] == pytest.approx(width)
    assert world.contacts.tolist() == [1]  # one touch, held
    off, gaps_off = _head_on(False)
    assert gaps_off.min() < 0.05 and off.contacts.tolist() == [0]  # they swim through each other


def test_separate_bodies_parts_overlapping_discs_to_touching_inside_the_walls():
    pos = np.array([[[0.0, 0.0], [0.05, 0.0], [1.0, 1.0]], [[1.95, 0.0], [2.0, 0.0], [-1.0, -1.0]]])
    width, limit = np.full((2, 3), 0.2), np.full((2, 3), 2.0)
    parted, touched = separate_bodies(pos, width, limit)
    assert touched.tolist() == [[True, False, False], [True, False, False]]
    np.testing.assert_allclose(parted[0, :2], [[-0.075, 0.0], [0.125, 0.0]])
    assert (np.abs(parted) <= 2.0).all() and parted[1, 1, 0] - parted[1, 0, 0] > 0.15


def test_capture_still_happens_at_the_capture_radius_with_contact_on():
    world = PoolWorld(WorldConfig(contact=True), evader=StillEvader())
    zeros = np.zeros((1, 3))
    world.reset([0], state=WorldState(pos=np.array([[[0.6, 0.0], [-1.5, -1.5], [0.0, 0.0]]]),
                                      heading=np.array([[math.pi, 0.0, 0.0]]), speed=zeros.copy(),
                                      yaw_rate=zeros.copy(), vel=np.zeros((1, 3, 2))))
    while not world.done[0]:
        world.step(np.array([[[2.0, 0.0], [-2.0, 0.0]]]))
    gap = np.linalg.norm(world.state.pos[0, 0] - world.state.pos[0, 2])
    assert world.captured[0] and 0.29 <= gap < 0.3 and world.contacts[0] == 0


# ---- tracker degradation --------------------------------------------------------------------
def _observed(tracker, seeds, steps=6):
    world = PoolWorld(WorldConfig(tracker=tracker), batch_size=len(seeds))
    obs, pursuer, out = world.reset(seeds), Intercept(), []
    truth = []
    for _ in range(steps):
        out.append(obs)
        truth.append(world.state.copy())
        obs = world.step(pursuer.act(obs)).obs
    return np.stack(out), truth, world


def test_an_exact_tracker_shows_the_poses_and_finite_difference_velocities():
    obs, truth, world = _observed(TrackerNoise(0.0, 0.0, 0.0, 0), np.arange(4))
    for k in range(1, len(truth)):
        s = truth[k]
        vel = (s.pos - truth[k - 1].pos) / world.config.dt
        np.testing.assert_allclose(obs[k], pursuer_observations(s.pos, vel, s.heading, 2), atol=1e-12)


def test_latency_shows_the_tracks_a_control_step_late():
    exact, _, _ = _observed(TrackerNoise(0.0, 0.0, 0.0, 0), np.arange(4))
    # The pursuers act on what they see, so compare the first late observation with the exact reset one.
    late, _, _ = _observed(TrackerNoise(0.0, 0.0, 0.0, 1), np.arange(4), steps=2)
    np.testing.assert_array_equal(late[0], exact[0])
    np.testing.assert_array_equal(late[1], exact[0])


def test_noise_and_dropout_rates_and_seeding():
    tracker = TrackerNoise(position_std=0.01, heading_std=0.05, dropout=0.3, latency_steps=0)
    seeds = np.arange(2000)
    world = PoolWorld(WorldConfig(tracker=tracker), batch_size=seeds.size)
    world.reset(seeds)
    error = world.tracks.pos - world.state.pos
    assert np.std(error) == pytest.approx(0.01, rel=0.05)
    heading_error = np.angle(np.exp(1j * (world.tracks.heading - world.state.heading)))
    assert np.std(heading_error) == pytest.approx(0.05, rel=0.05)
    before = world.tracks.pos.copy()
    world.step(np.zeros((seeds.size, 2, 2)))
    held = (world.tracks.pos == before).all(axis=-1)
    assert held.mean() == pytest.approx(0.3, abs=0.02)
    assert (world.tracks.age[held] == 1).all() and (world.tracks.age[~held] == 0).all()
    one, _, _ = _observed(tracker, seeds[5:6])
    many, _, _ = _observed(tracker, seeds[:8])
    np.testing.assert_array_equal(one[:, 0], many[:, 5])


def test_the_evader_and_the_capture_read_the_true_poses_through_a_tracker():
    seeds = np.arange(6)
    plain = PoolWorld(WorldConfig(horizon=10), batch_size=6)
    noisy = PoolWorld(WorldConfig(horizon=10, tracker=MOCK_HIL.scaled(5.0)), batch_size=6)
    plain.reset(seeds)
    noisy.reset(seeds)
    actions = np.zeros((6, 2, 2))
    for _ in range(10):
        plain.step(actions)
        noisy.step(actions)
    np.testing.assert_array_equal(plain.state.pos, noisy.state.pos)

"""Per-environment restarts (PoolWorld.reset_envs): a restarted environment plays what a reset of it alone
gives, the others go on untouched; the evaders' reset_envs; environments taking the evaders in turn."""

import dataclasses

import numpy as np
import pytest

from sharkswarm.sim.evaders import EvaderMix, EvaderTurns, make_evader
from sharkswarm.sim.motion import EVADER_PROFILE, PURSUER_PROFILE
from sharkswarm.sim.tracker_noise import TrackerNoise
from sharkswarm.sim.world import PoolWorld, WorldConfig

# every source of per-environment state at once: process noise, a degraded tracker with latency, contact
NOISY = WorldConfig(n_pursuers=3, horizon=30, process_noise=True, contact=True,
                    pursuer_profile=dataclasses.replace(PURSUER_PROFILE, speed_noise=0.05, yaw_noise=0.1),
                    evader_profile=dataclasses.replace(EVADER_PROFILE, speed_noise=0.05, yaw_noise=0.1),
                    tracker=TrackerNoise(position_std=0.01, heading_std=0.05, dropout=0.2, latency_steps=1))


def actions(rng, b, n=3):
    return rng.uniform(-2.0, 2.0, size=(b, n, 2))


def solo(seed, evader, config=NOISY):
    world = PoolWorld(config, 1, make_evader(evader))
    world.reset([seed])
    return world


def play(world, moves):
    return [(r.obs, r.reward, r.done) for r in (world.step(m) for m in moves)]


def assert_same(rows, reference):
    for (obs, reward, done), (obs_ref, reward_ref, done_ref) in zip(rows, reference, strict=True):
        np.testing.assert_array_equal(obs, obs_ref)
        np.testing.assert_array_equal(reward, reward_ref)
        np.testing.assert_array_equal(done, done_ref)


@pytest.mark.parametrize("evader", ["random", "juke", "switch", "feint", "wall", "heuristic"])
def test_a_restarted_environment_plays_its_seed_and_the_others_go_on(evader):
    rng = np.random.default_rng(0)
    before, after = [actions(rng, 3) for _ in range(5)], [actions(rng, 3) for _ in range(8)]
    world = PoolWorld(NOISY, 3, make_evader(evader))
    world.reset([11, 12, 13])
    play(world, before)
    world.reset_envs(np.array([False, True, False]), [77])
    assert world.t.tolist() == [5, 0, 5] and not world.done[1]
    rows = play(world, after)
    for b, seed in ((0, 11), (2, 13)):  # as if nothing had happened to environment 1
        reference = solo(seed, evader)
        play(reference, [m[b: b + 1] for m in before])
        assert_same([(o[b: b + 1], r[b: b + 1], d[b: b + 1]) for o, r, d in rows],
                    play(reference, [m[b: b + 1] for m in after]))
    assert_same([(o[1:2], r[1:2], d[1:2]) for o, r, d in rows], play(solo(77, evader), [m[1:2] for m in after]))


def test_restarting_every_environment_is_a_reset():
    rng = np.random.default_rng(1)
    moves = [actions(rng, 2) for _ in range(6)]
    world = PoolWorld(NOISY, 2, make_evader("switch"))
    world.reset([1, 2])
    play(world, moves)
    obs = world.reset_envs(np.ones(2, dtype=bool), [5, 6])
    fresh = PoolWorld(NOISY, 2, make_evader("switch"))
    np.testing.assert_array_equal(obs, fresh.reset([5, 6]))
    assert_same(play(world, moves), play(fresh, moves))


def test_turns_give_each_environment_its_next_evader():
    config = WorldConfig(n_pursuers=2, horizon=20)
    names = ["heuristic", "random", "random", "juke"]
    turns = EvaderTurns(names)
    world = PoolWorld(config, 3, turns)
    world.reset([1, 2, 3])
    assert turns.evaders() == ["heuristic", "random", "random"]
    rng = np.random.default_rng(2)
    moves = [actions(rng, 3, 2) for _ in range(4)]
    play(world, moves)
    world.reset_envs(np.array([True, False, True]), [8, 9])
    assert turns.evaders() == ["random", "random", "juke"]
    world.reset_envs(np.array([False, False, True]), [10])
    assert turns.evaders() == ["random", "random", "heuristic"]  # environment 2's fourth turn wraps round
    rows = play(world, moves)
    for b, (seed, evader) in enumerate([(8, "random"), (2, "random"), (10, "heuristic")]):
        reference = solo(seed, evader, config)
        if b == 1:
            play(reference, [m[1:2] for m in moves])
        assert_same([(o[b: b + 1], r[b: b + 1], d[b: b + 1]) for o, r, d in rows],
                    play(reference, [m[b: b + 1] for m in moves]))
    with pytest.raises(ValueError, match="at least one"):
        EvaderTurns([])


def test_a_mix_restarts_the_rows_of_each_of_its_evaders():
    config = WorldConfig(n_pursuers=2, horizon=20)
    world = PoolWorld(config, 3, EvaderMix([make_evader("random"), make_evader("juke")], [1, 0, 1]))
    world.reset([1, 2, 3])
    rng = np.random.default_rng(3)
    play(world, [actions(rng, 3, 2) for _ in range(3)])
    world.reset_envs(np.array([False, True, True]), [40, 41])
    moves = [actions(rng, 3, 2) for _ in range(5)]
    rows = play(world, moves)
    for b, (seed, evader) in ((1, (40, "random")), (2, (41, "juke"))):
        assert_same([(o[b: b + 1], r[b: b + 1], d[b: b + 1]) for o, r, d in rows],
                    play(solo(seed, evader, config), [m[b: b + 1] for m in moves]))


class Unrestartable:
    def reset(self, batch_size, seeds, config):
        pass

    def act(self, world):
        return np.zeros((world.batch_size, 2))


def test_bad_restarts_are_named():
    world = PoolWorld(WorldConfig(), 2)
    with pytest.raises(RuntimeError, match="reset"):
        world.reset_envs(np.ones(2, dtype=bool), [1, 2])
    world.reset([1, 2])
    with pytest.raises(ValueError, match="mask must have shape"):
        world.reset_envs(np.ones(3, dtype=bool), [1, 2, 3])
    with pytest.raises(ValueError, match="1 seeds for 2 restarted"):
        world.reset_envs(np.ones(2, dtype=bool), [1])
    world.evader = Unrestartable()
    with pytest.raises(ValueError, match="cannot restart"):
        world.reset_envs(np.array([True, False]), [1])

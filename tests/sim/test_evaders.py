"""Evader policies: a mix of them in one batch plays each environment as its own evader would; the scripted
evaders, each doing what it is named for; the held-out ones refused for training."""

import functools
from pathlib import Path

import numpy as np
import pytest

from sharkswarm.sim import evaders

from sharkswarm.sim.evaders import (EVADERS, HELD_OUT_EVADERS, EvaderMix, FleeEvader, GapEvader, JukeEvader,
                                    MaxMinEvader, RandomEvader, SwitchEvader, WallEvader,
                                    check_training_evader, learned_evader_graph, make_evader)
from sharkswarm.sim.motion import ACTION_BOUND
from sharkswarm.sim.pursuers import Intercept
from sharkswarm.sim.world import PoolWorld, WorldConfig, WorldState


def _positions(evader, seeds, steps=20):
    world = PoolWorld(WorldConfig(), batch_size=len(seeds), evader=evader)
    obs, pursuer = world.reset(seeds), Intercept()
    for _ in range(steps):
        obs = world.step(pursuer.act(obs)).obs
    return world.state.pos


def test_the_shipped_learned_evader_is_the_file_its_package_declares_and_sim_names_no_such_file():
    from sharkswarm.models.shipped import SHIPPED_EVADER

    assert learned_evader_graph("learned") == SHIPPED_EVADER and SHIPPED_EVADER.is_file()
    assert make_evader("learned").path == SHIPPED_EVADER
    assert learned_evader_graph("learned:other.onnx") == Path("other.onnx") and learned_evader_graph("heuristic") is None
    sim = Path(evaders.__file__).parent
    assert not [f.name for f in sim.glob("*.py") if "evader_ddpg" in f.read_text() or "\"models\"" in f.read_text()]


def test_without_a_declared_shipped_evader_learned_names_the_way_out(monkeypatch):
    monkeypatch.setattr(evaders, "entry_points", lambda **_: [])
    evaders.shipped_learned_graph.cache_clear()
    try:
        with pytest.raises(ValueError, match="sharkswarm.evader_graphs.*learned:PATH"):
            make_evader("learned")
    finally:
        evaders.shipped_learned_graph.cache_clear()
    make_evader("heuristic")  # the others need no graph


def test_a_mix_plays_every_environment_as_its_own_evader_alone_would():
    seeds = np.arange(6)
    assignment = np.array([2, 0, 1, 1, 0, 2])
    learned = functools.partial(make_evader, "learned")
    mixed = _positions(EvaderMix([FleeEvader(), RandomEvader(), learned()], assignment), seeds)
    for k, make in enumerate((FleeEvader, RandomEvader, learned)):
        rows = np.flatnonzero(assignment == k)
        np.testing.assert_allclose(mixed[rows], _positions(make(), seeds[rows]), atol=1e-9)


def test_a_mix_names_a_bad_assignment():
    with pytest.raises(ValueError, match="assignment"):
        EvaderMix([RandomEvader()], [0, 1])
    mix = EvaderMix([RandomEvader(), FleeEvader()], [0, 1])
    with pytest.raises(ValueError, match="batch has 3"):
        PoolWorld(WorldConfig(), batch_size=3, evader=mix).reset(np.arange(3))


# ---- the scripted evaders -------------------------------------------------------------------

SCRIPTED = ["juke", "maxmin", "gap", "switch", "wall", "feint"]


def _state(pos, heading, vel=None):
    pos = np.asarray(pos, dtype=float)[None]
    zeros = np.zeros(pos.shape[:2])
    vel = np.zeros(pos.shape) if vel is None else np.asarray(vel, dtype=float)[None]
    return WorldState(pos=pos, heading=np.asarray(heading, dtype=float)[None], speed=zeros.copy(),
                      yaw_rate=zeros.copy(), vel=vel)


def _first_action(evader, pos, heading, vel=None, seed=0):
    world = PoolWorld(WorldConfig(), batch_size=1, evader=evader)
    world.reset([seed], state=_state(pos, heading, vel))
    return evader.act(world)[0]


@pytest.mark.parametrize("name", SCRIPTED)
def test_a_scripted_evader_gives_bounded_actions_and_the_same_episode_in_any_batch(name):
    seeds = np.array([3, 8, 21])
    together = _positions(make_evader(name), seeds, steps=12)
    alone = _positions(make_evader(name), seeds[1:2], steps=12)
    np.testing.assert_array_equal(together[1:2], alone)
    world = PoolWorld(WorldConfig(), batch_size=3, evader=make_evader(name))
    world.reset(seeds)
    actions = world.evader.act(world)
    assert actions.shape == (3, 2) and np.isfinite(actions).all() and (np.abs(actions) <= ACTION_BOUND).all()


def test_the_registry_holds_every_scripted_evader_and_the_held_out_ones_only_for_evaluation():
    assert set(SCRIPTED) <= set(EVADERS) and set(HELD_OUT_EVADERS) == {"wall", "feint"}
    for name in HELD_OUT_EVADERS:
        make_evader(name)
        with pytest.raises(ValueError, match=f"eval_evaders: evader '{name}' is held out"):
            check_training_evader(name, "eval_evaders")
    for name in set(EVADERS) - set(HELD_OUT_EVADERS):
        assert check_training_evader(name) == name


def test_juke_turns_sharply_away_once_a_pursuer_closes_in():
    juke = JukeEvader(trigger=(0.8, 0.8), angle=1.3, spread=0.0)
    # A pursuer 0.6 m behind, closing straight in and leading to the evader's left: a full turn to the right.
    near = _first_action(juke, [[-0.6, 0.0], [-1.8, 1.8], [0.0, 0.0]], [0.0, 0.0, 0.0], vel=[[0.2, 0.05], [0, 0], [0, 0]])
    assert near[0] == ACTION_BOUND and near[1] == -ACTION_BOUND
    assert juke.heading[0] == pytest.approx(-1.3)
    # Far pursuers: it flees straight on (ahead is away from both), no turn.
    far = _first_action(JukeEvader(trigger=(0.8, 0.8)), [[-1.5, 0.1], [-1.5, -0.1], [0.0, 0.0]], [0.0, 0.0, 0.0])
    assert abs(far[1]) < 0.2


def test_gap_slips_between_a_pincer_and_flees_a_team_on_one_side():
    pincer = _first_action(GapEvader(), [[-0.8, 0.0], [0.8, 0.0], [0.0, 0.0]], [0.0, 0.0, 0.5])
    assert pincer[1] == ACTION_BOUND  # heading +0.5 rad: turns towards +y, the bisector of the opening up
    one_side = _first_action(GapEvader(), [[-0.8, 0.3], [-0.8, -0.3], [0.0, 0.0]], [0.0, 0.0, 0.0])
    assert abs(one_side[1]) < 1e-9  # straight on, away from both


def test_maxmin_turns_back_from_a_pursuer_ahead_and_keeps_away():
    world = PoolWorld(WorldConfig(), batch_size=1, evader=MaxMinEvader())
    world.reset([0], state=_state([[0.7, 0.1], [-1.8, -1.8], [0.0, 0.0]], [np.pi, 0.0, 0.0]))
    first = world.evader.act(world)[0]
    assert abs(first[1]) == ACTION_BOUND  # a full turn, not on into the pursuer
    for _ in range(8):  # the pursuers hold still; a U-turn at 0.8 rad/s takes 4 s
        world.step(np.tile([-ACTION_BOUND, 0.0], (1, 2, 1)))
    assert np.linalg.norm(world.state.pos[0, 2] - world.state.pos[0, 0]) > 0.9  # from 0.71 m


def test_switch_plays_its_first_strategy_then_changes_at_its_step():
    seeds = np.arange(200)
    switch = SwitchEvader(switch_steps=(10, 40))
    switch.reset(seeds.size, seeds, WorldConfig())
    assert (switch.first != switch.second).all() and set(switch.first) == set(switch.second) == {0, 1, 2, 3}
    assert switch.switch_at.min() >= 10 and switch.switch_at.max() <= 40
    world = PoolWorld(WorldConfig(), batch_size=seeds.size, evader=switch)
    world.reset(seeds)
    played = switch.act(world)
    for k, strategy in enumerate((FleeEvader, JukeEvader, MaxMinEvader, GapEvader)):
        alone = strategy()
        alone.reset(seeds.size, seeds, WorldConfig())
        rows = switch.first == k
        np.testing.assert_array_equal(played[rows], alone.act(world)[rows])
    for k, strategy in enumerate(switch.strategies):  # each strategy marked by its index
        strategy.act = lambda world, k=k: np.full((seeds.size, 2), float(k))
    switch.steps = 0
    for step in range(45):
        expected = np.where(step < switch.switch_at, switch.first, switch.second).astype(float)
        np.testing.assert_array_equal(switch.act(world)[:, 0], expected)


def test_wall_runs_laps_near_the_walls():
    world = PoolWorld(WorldConfig(), batch_size=16, evader=WallEvader())
    obs, pursuer = world.reset(np.arange(16)), Intercept()
    gaps = []
    for t in range(40):
        obs = world.step(pursuer.act(obs)).obs
        if t >= 15:
            e = world.state.pos[~world.done, -1]
            gaps.append(2.0 - np.abs(e).max(axis=1))
    gaps = np.concatenate(gaps)
    assert gaps.size and np.median(gaps) < 0.6
    lap = WallEvader._lap_point(WallEvader._lap_position(np.array([[1.5, 0.3], [-0.2, -1.5]]), 1.5), 1.5)
    np.testing.assert_allclose(lap, [[1.5, 0.3], [-0.2, -1.5]])

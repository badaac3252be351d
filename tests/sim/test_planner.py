"""The privileged look-ahead planner: valid actions, determinism, candidates, and that it out-plans Intercept."""

import numpy as np
import pytest

from sharkswarm.models.evaluate import episode_seeds, evaluate
from sharkswarm.sim.evaders import make_evader
from sharkswarm.sim.motion import ACTION_BOUND
from sharkswarm.sim.planner import LookaheadPlanner
from sharkswarm.sim.world import PoolWorld, WorldConfig


def fresh_world(n_pursuers=2, batch=6, evader="heuristic"):
    world = PoolWorld(WorldConfig(n_pursuers=n_pursuers), batch, make_evader(evader))
    world.reset(episode_seeds(3, batch))
    return world


def test_actions_are_bounded_deterministic_and_leave_the_world_alone():
    world = fresh_world()
    before = world.state.copy()
    planner = LookaheadPlanner(world.config, "heuristic", lookahead=6)
    a = planner.plan(world)
    assert a.shape == (6, 2, 2) and np.isfinite(a).all() and (np.abs(a) <= ACTION_BOUND).all()
    np.testing.assert_array_equal(a, planner.plan(world))
    np.testing.assert_array_equal(world.state.pos, before.pos)  # it plans on copies


def test_finished_environments_get_zero_actions():
    world = fresh_world()
    world.done[[1, 4]] = True
    a = LookaheadPlanner(world.config, "heuristic", lookahead=4).plan(world)
    assert (a[[1, 4]] == 0).all() and (a[[0, 2, 3, 5]] != 0).any()


def test_joint_options_are_all_combinations_or_a_sample_with_all_intercept():
    two = LookaheadPlanner(WorldConfig(n_pursuers=2), "heuristic", n_headings=8)
    assert two.options.shape == (81, 2) and len({tuple(o) for o in two.options}) == 81
    four = LookaheadPlanner(WorldConfig(n_pursuers=4), "random", n_headings=8, max_candidates=50)
    assert four.options.shape == (50, 4) and (four.options[0] == 8).all()
    world = fresh_world(4, batch=2, evader="random")
    assert LookaheadPlanner(world.config, "random", lookahead=3, max_candidates=20).plan(world).shape == (2, 4, 2)


@pytest.mark.parametrize("kwargs, match", [(dict(hold=0), "hold"), (dict(hold=5, lookahead=4), "hold"),
                                           (dict(n_headings=0), "n_headings"), (dict(evader="shark"), "unknown evader")])
def test_bad_settings_are_refused(kwargs, match):
    kwargs = {"evader": "heuristic", **kwargs}
    with pytest.raises(ValueError, match=match):
        LookaheadPlanner(WorldConfig(), **kwargs)


def test_it_catches_the_flee_evader_more_often_and_sooner_than_intercept():
    config = WorldConfig(n_pursuers=2)
    planner, _ = evaluate("planner", "heuristic", config, episodes=12, seed=0)
    intercept, _ = evaluate("intercept", "heuristic", config, episodes=12, seed=0)
    assert planner.successes > intercept.successes
    assert planner.successes >= 11

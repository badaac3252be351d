"""A policy's observation layout travels with it: policy file → model card → the runtime's observations."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from sharkswarm.models.export import build_card, export_network  # noqa: E402
from sharkswarm.models.onnx_policy import OnnxPolicy  # noqa: E402
from sharkswarm.models.policy import PolicyConfig, TeamPolicy  # noqa: E402
from sharkswarm.runtime.nodes.agents import PursuerBatch  # noqa: E402
from sharkswarm.runtime.config import mock_config  # noqa: E402
from sharkswarm.runtime.nodes.team import Team  # noqa: E402
from sharkswarm.sim.observation import pursuer_observations  # noqa: E402
from sharkswarm.sim.world import WorldConfig  # noqa: E402


def test_an_ego_policy_runs_on_ego_observations_in_the_runtime(tmp_path):
    torch.manual_seed(0)
    team_policy = TeamPolicy(PolicyConfig(window=4, observation="ego-v2"))
    path = export_network(team_policy.nets[0], build_card(team_policy, WorldConfig(observation="ego-v2"), {}, {}),
                          tmp_path / "ego.onnx")
    policy = OnnxPolicy(path)
    assert policy.layout == "ego-v2" and policy.card.observation["layout"] == "ego-v2"
    assert policy.card.observation["evader"][0] == "evader_forward"
    team = Team.from_config(mock_config(2), policy.card.dt)
    rng = np.random.default_rng(1)
    pos, vel = rng.uniform(-1.5, 1.5, (1, 3, 2)), rng.normal(0, 0.1, (1, 3, 2))
    heading = rng.uniform(-3, 3, (1, 3))
    mu = PursuerBatch(team, policy).step(1, 0.0, pos, vel, heading)  # episode 1, its first tick
    ego, _, _ = policy.step(pursuer_observations(pos, vel, heading, 2, "ego-v2")[0], policy.initial_state(2))
    world, _, _ = policy.step(pursuer_observations(pos, vel, heading, 2, "world-v1")[0], policy.initial_state(2))
    assert np.allclose(mu, ego) and not np.allclose(mu, world)

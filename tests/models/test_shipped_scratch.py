"""The from-scratch M²GRPO policy: its file says how it was made, and its graph is the policy."""

import hashlib
from pathlib import Path

import numpy as np
import pytest
import torch

from sharkswarm.models.magrpo import TrainConfig, make_config
from sharkswarm.models.onnx_policy import OnnxPolicy
from sharkswarm.models.policy import load_policy
from sharkswarm.models.shipped import SHIPPED_EVADER
from sharkswarm.sim.evaders import RandomEvader
from sharkswarm.sim.world import PoolWorld, WorldConfig

POLICIES = Path(__file__).parents[2] / "models" / "policies"
SCRATCH, SCRATCH_GRAPH = POLICIES / "m2grpo_scratch.pt", POLICIES / "m2grpo_scratch.onnx"

pytestmark = pytest.mark.skipif(not SCRATCH.is_file(), reason="no from-scratch policy committed")


def test_the_from_scratch_policy_used_no_imitation_no_planner_and_no_initial_weights():
    metadata = torch.load(SCRATCH, map_location="cpu", weights_only=False)["metadata"]
    config = metadata["config"]
    assert config["bc_rounds"] == 0 and config["init_policy"] == ""
    # exactly the committed `scratch` preset with its seed (fields added since at their defaults):
    # the reproduce command in docs/results.md
    assert TrainConfig(**config).to_dict() == make_config("scratch", overrides=[f"seed={config['seed']}"]).to_dict()
    # trained and selected against the committed learned evader, byte for byte
    assert metadata["evader_graphs"]["learned"] == hashlib.sha256(SHIPPED_EVADER.read_bytes()).hexdigest()


def test_its_graph_reads_the_ego_layout_and_matches_the_policy_over_an_episode():
    team, graph = load_policy(SCRATCH), OnnxPolicy(SCRATCH_GRAPH)
    assert team.config.observation == graph.layout == "ego-v2"
    world = PoolWorld(WorldConfig(observation="ego-v2"), batch_size=2, evader=RandomEvader())
    obs, state, history, mus = world.reset(seeds=[5, 6]), graph.initial_state(4), [], []
    for _ in range(60):
        history.append(obs)
        mu, _, state = graph.step(obs.reshape(4, -1), state)
        mus.append(mu.reshape(2, 2, 2))
        obs = world.step(mus[-1].astype(np.float64)).obs
    with torch.no_grad():
        mu_torch, _ = team(torch.as_tensor(np.stack(history, axis=2), dtype=torch.float32))
    assert np.abs(np.stack(mus, axis=2) - mu_torch.numpy()).max() <= 1e-4

"""The model card specifies the observation: a builder written from its prose alone drives the graph like the runtime.

`card_observation` below is written from the card's words (rules, field definitions, worked
example), not from sim/observation.py: it does not import it and keeps its own field lists.
"""

import math

import numpy as np
import onnxruntime as ort
import pytest
import torch

from sharkswarm.models.export import build_card, export_network
from sharkswarm.models.onnx_policy import OnnxPolicy
from sharkswarm.models.policy import PolicyConfig, TeamPolicy
from sharkswarm.runtime.nodes.agents import PursuerBatch
from sharkswarm.runtime.config import mock_config
from sharkswarm.runtime.nodes.team import Team
from sharkswarm.sim.observation import LAYOUT_FIELDS
from sharkswarm.sim.world import WorldConfig

# Field names in order as this builder produces them, from the card's field definitions.
OWN_FIELDS = {
    "world-v1": (["x", "y", "cos_heading", "sin_heading", "vx", "vy"],
                 ["evader_dx", "evader_dy", "evader_distance", "evader_vx", "evader_vy", "evader_x", "evader_y",
                  "evader_cos_heading", "evader_sin_heading"],
                 ["teammate_dx", "teammate_dy", "teammate_dvx", "teammate_dvy"]),
    "ego-v2": (["x", "y", "cos_heading", "sin_heading", "v_forward", "v_left"],
               ["evader_forward", "evader_left", "evader_distance", "evader_v_forward", "evader_v_left",
                "evader_x", "evader_y", "evader_cos_relative_heading", "evader_sin_relative_heading"],
               ["teammate_forward", "teammate_left", "teammate_dv_forward", "teammate_dv_left"]),
}


def card_observation(layout, robots, me):
    """(self_obs, evader_obs, teammates (5, 4), teammate_mask (5,)) of pursuer `me`; robots: (x, y, θ, vx, vy)
    per robot, pursuers first, the evader last."""
    x, y, th, vx, vy = robots[me]
    ex, ey, eth, evx, evy = robots[-1]
    c, s = math.cos(th), math.sin(th)

    def frame(u, v):  # the pursuer's body frame: forward along its heading, left 90° anticlockwise
        return (u * c + v * s, -u * s + v * c) if layout == "ego-v2" else (u, v)

    dx, dy = ex - x, ey - y
    own = [x, y, c, s, *frame(vx, vy)]
    heading = (math.cos(eth - th), math.sin(eth - th)) if layout == "ego-v2" else (math.cos(eth), math.sin(eth))
    evader = [*frame(dx, dy), math.hypot(dx, dy), *frame(evx, evy), ex, ey, *heading]
    mates = np.zeros((5, 4))
    mask = np.zeros(5, dtype=bool)
    others = [j for j in range(len(robots) - 1) if j != me]  # ascending index, itself skipped, real ones first
    for k, j in enumerate(others):
        xj, yj, _, vxj, vyj = robots[j]
        mates[k] = [*frame(xj - x, yj - y), *frame(vxj - vx, vyj - vy)]
        mask[k] = True
    return np.array(own), np.array(evader), mates, mask


def _graph(layout, tmp_path):
    torch.manual_seed(1)
    team = TeamPolicy(PolicyConfig(observation=layout)).eval()
    card = build_card(team, WorldConfig(observation=layout), training={}, evaluation={})
    return OnnxPolicy(export_network(team.nets[0], card, tmp_path / f"{layout}.onnx"))


@pytest.mark.parametrize("layout", list(LAYOUT_FIELDS))
def test_the_worked_example_follows_from_the_prose(layout, tmp_path):
    graph = _graph(layout, tmp_path)
    spec = graph.card.observation
    assert spec["layout"] == layout and (spec["self"], spec["evader"], spec["teammate"]) == OWN_FIELDS[layout]
    assert set(spec["fields"]) >= set(sum(OWN_FIELDS[layout], []))  # every field defined in words
    for rule in ("frame", "heading", "units", "signs", "teammates", "tensors", "episode_start"):
        assert spec["rules"][rule]
    ex = spec["example"]
    robots = [(r["x"], r["y"], r["heading"], r["vx"], r["vy"]) for r in ex["robots"]]
    own, evader, mates, mask = card_observation(layout, robots, ex["pursuer"])
    np.testing.assert_allclose(own, ex["self_obs"], atol=1e-12)
    np.testing.assert_allclose(evader, ex["evader_obs"], atol=1e-12)
    np.testing.assert_allclose(mates, ex["teammates"], atol=1e-12)
    assert mask.tolist() == ex["teammate_mask"]
    np.testing.assert_allclose(np.concatenate([own, evader, mates[mask].ravel()]), ex["row"], atol=1e-12)
    width = graph.card.interface["state"]["width"]
    session = ort.InferenceSession(str(graph.path), providers=["CPUExecutionProvider"])
    mu = session.run(["mu"], {"self_obs": own[None].astype(np.float32), "evader_obs": evader[None].astype(np.float32),
                              "teammates": mates[None].astype(np.float32), "teammate_mask": mask[None],
                              "state": np.zeros((1, width), np.float32)})[0]
    np.testing.assert_allclose(mu[0], ex["mu_first_step"], atol=1e-6)


@pytest.mark.parametrize("layout", list(LAYOUT_FIELDS))
def test_observations_from_the_card_give_the_runtime_actions(layout, tmp_path):
    graph = _graph(layout, tmp_path)
    n = 3
    team = Team.from_config(mock_config(n), graph.card.dt)
    batch = PursuerBatch(team, graph)
    session = ort.InferenceSession(str(graph.path), providers=["CPUExecutionProvider"])
    state = np.zeros((n, graph.card.interface["state"]["width"]), np.float32)  # the episode start, in words
    rng = np.random.default_rng(4)
    pos, heading = rng.uniform(-1.5, 1.5, (n + 1, 2)), rng.uniform(-math.pi, math.pi, n + 1)
    for k in range(12):
        vel = rng.normal(0, 0.1, (n + 1, 2))
        pos, heading = pos + 0.5 * vel, heading + rng.normal(0, 0.3, n + 1)
        runtime_mu = batch.step(0, 0.5 * k, pos[None], vel[None], heading[None])
        robots = [(*pos[i], heading[i], *vel[i]) for i in range(n + 1)]
        rows = [card_observation(layout, robots, i) for i in range(n)]
        feed = {name: np.stack([r[j] for r in rows]).astype(np.float32 if j < 3 else bool)
                for j, name in enumerate(("self_obs", "evader_obs", "teammates", "teammate_mask"))}
        mu, state = session.run(["mu", "next_state"], {**feed, "state": state})
        np.testing.assert_allclose(mu, runtime_mu, atol=1e-5)

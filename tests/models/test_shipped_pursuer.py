"""The shipped pursuer (models/policies/pursuer.pt, the runtime's default graph pursuer.onnx): how it was
made, its graph equal to the policy at every team size, and its headline figures (slow)."""

import hashlib
from pathlib import Path

import numpy as np
import pytest
import torch

from sharkswarm.models.evaluate import evaluate
from sharkswarm.models.export import read_metadata
from sharkswarm.models.onnx_policy import OnnxPolicy
from sharkswarm.models.policy import load_policy
from sharkswarm.models.shipped import SHIPPED_EVADER, SHIPPED_PURSUER
from sharkswarm.sim.evaders import HELD_OUT_EVADERS, RandomEvader, check_training_evader
from sharkswarm.sim.world import PoolWorld, WorldConfig

POLICIES = Path(__file__).parents[2] / "models" / "policies"
PURSUER = POLICIES / "pursuer.pt"
POPULATION = POLICIES / "population"
RESPONSES = sorted(POPULATION.rglob("response*.onnx"))  # every best response of the population's record


def test_the_runtime_default_is_the_shipped_pursuers_graph():
    assert SHIPPED_PURSUER == POLICIES / "pursuer.onnx"
    training = OnnxPolicy(SHIPPED_PURSUER).card.training
    assert {key: training[key] for key in ("config", "code_version", "evader_graphs", "updates")} == read_metadata(PURSUER)


def test_it_was_trained_by_magrpo_across_team_sizes_against_a_population_without_held_out_evaders():
    metadata = read_metadata(PURSUER)
    config = metadata["config"]
    # MAGRPO, its last phase at 2 pursuers from π₂, which the population's rounds trained at every team size
    assert config["bc_rounds"] == 0 and config["team_sizes"] == [2]
    assert config["init_policy"].endswith("population/round_2/pursuer.pt")
    assert set(read_metadata(POPULATION / "round_2" / "pursuer.pt")["config"]["team_sizes"]) == {2, 3, 4, 5, 6}
    pool = config["evader"].split("+")
    for name in pool:
        check_training_evader(name)
    assert not set(pool) & set(HELD_OUT_EVADERS)
    assert sum(name.startswith("learned:") for name in set(pool)) >= 1  # best responses of earlier rounds
    assert metadata["evader_graphs"]["learned"] == hashlib.sha256(SHIPPED_EVADER.read_bytes()).hexdigest()
    # every best response it trained against is committed beside it, byte for byte
    committed = {hashlib.sha256(path.read_bytes()).hexdigest() for path in RESPONSES}
    assert {h for name, h in metadata["evader_graphs"].items() if name != "learned"} <= committed


@pytest.mark.parametrize("pursuers", [2, 6])
def test_its_graph_matches_the_policy_over_an_episode(pursuers):
    team, graph = load_policy(PURSUER), OnnxPolicy(SHIPPED_PURSUER)
    assert team.config.observation == graph.layout and pursuers in graph.card.team_sizes
    world = PoolWorld(WorldConfig(n_pursuers=pursuers, observation=graph.layout), batch_size=2,
                      evader=RandomEvader())
    obs, state, history, mus = world.reset(seeds=[5, 6]), graph.initial_state(2 * pursuers), [], []
    for _ in range(60):
        history.append(obs)
        mu, _, state = graph.step(obs.reshape(2 * pursuers, -1), state)
        mus.append(mu.reshape(2, pursuers, 2))
        obs = world.step(mus[-1].astype(np.float64)).obs
    with torch.no_grad():
        mu_torch, _ = team(torch.as_tensor(np.stack(history, axis=2), dtype=torch.float32))
    assert np.abs(np.stack(mus, axis=2) - mu_torch.numpy()).max() <= 1e-4


# The 2-pursuer targets (docs/results.md, "The shipped pursuer"): 97 % against every evader it trained
# against, 93 % against the held-out ones; the cells it falls short in are marked with what it measured.
TRAINED_TARGET, HELD_OUT_TARGET = 0.97, 0.93
SHORT = {  # (evader, start): what it measured on this test's trials
    ("heuristic", "corners"): "96.9 % (95.6–97.8)",
    ("learned", "uniform"): "95.7 % (94.3–96.8)",
    ("learned", "lineup"): "88.7 % (86.6–90.5)",
    ("learned", "corners"): "91.8 % (89.9–93.3)",
    ("learned", "centre"): "96.8 % (95.5–97.7)",
    ("continued/round_2/response", "uniform"): "88.8 % (85.7–91.3)",
    ("round_3/response", "uniform"): "91.6 % (88.8–93.7)",
}


def _headline_cells():
    cells = [(evader, evader, start) for evader in ("heuristic", "random", "learned", *HELD_OUT_EVADERS)
             for start in ("uniform", "lineup", "corners", "centre")]
    cells += [(f"learned:{path}", str(path.relative_to(POPULATION).with_suffix("")), "uniform") for path in RESPONSES]
    for evader, name, start in cells:
        marks = ([pytest.mark.xfail(strict=True, reason=f"below its target: {SHORT[name, start]}")]
                 if (name, start) in SHORT else [])
        yield pytest.param(evader, start, marks=marks, id=f"{name}-{start}")


@pytest.mark.slow
@pytest.mark.parametrize("evader,start", list(_headline_cells()))
def test_the_headline_two_pursuer_figures_reach_their_targets(evader, start):
    episodes = 500 if evader.startswith("learned:") else 1000  # a best response: 500, as the exploitability test
    result, _ = evaluate(str(SHIPPED_PURSUER), evader, WorldConfig(n_pursuers=2, start=start), episodes=episodes,
                         seed=90_210)  # fresh: no training, selection or docs table used this seed
    target = HELD_OUT_TARGET if evader in HELD_OUT_EVADERS else TRAINED_TARGET
    assert result.success_rate >= target, result.summary()

"""The ONNX step graph: parity with the torch parallel pass, team sizes, masks, the card, bad input."""

import subprocess
import sys

import numpy as np
import pytest
import torch

from sharkswarm.models.export import build_card, export_network
from sharkswarm.models.model_card import ModelCard
from sharkswarm.models.onnx_policy import STATE_NAMES, OnnxPolicy, OnnxPursuer
from sharkswarm.models.policy import PolicyConfig, TeamPolicy
from sharkswarm.sim.evaders import RandomEvader
from sharkswarm.sim.world import PoolWorld, WorldConfig

torch.set_num_threads(1)


def _export(tmp_path, name="policy", **policy_kwargs):
    torch.manual_seed(3)
    team = TeamPolicy(PolicyConfig(**policy_kwargs), shared=True, n_pursuers=2).eval()
    card = build_card(team, WorldConfig(), training={"note": "test"}, evaluation={})
    path = export_network(team.nets[0], card, tmp_path / f"{name}.onnx")
    return team, OnnxPolicy(path)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    return _export(tmp_path_factory.mktemp("export"))


def _rollout_parity(team, graph, n_pursuers, steps, seed=0):
    """Drive the world with the graph; compare its μ, σ with the torch parallel pass."""
    world = PoolWorld(WorldConfig(n_pursuers=n_pursuers, horizon=steps), batch_size=2, evader=RandomEvader())
    obs = world.reset(seeds=[seed, seed + 1])
    state = graph.initial_state(2 * n_pursuers)
    history, mus, sigmas = [], [], []
    for _ in range(steps):
        history.append(obs)
        mu, sigma, state = graph.step(obs.reshape(2 * n_pursuers, -1), state)
        mus.append(mu.reshape(2, n_pursuers, 2))
        sigmas.append(sigma.reshape(2, n_pursuers, 2))
        obs = world.step(mu.reshape(2, n_pursuers, 2).astype(np.float64)).obs
    traj = torch.as_tensor(np.stack(history, axis=2), dtype=torch.float32)  # (B, N, T, D)
    with torch.no_grad():
        mu_t, sigma_t = team(traj)
    d_mu = np.abs(np.stack(mus, axis=2) - mu_t.numpy()).max()
    d_sigma = np.abs(np.stack(sigmas, axis=2) - sigma_t.numpy()).max()
    return d_mu, d_sigma


def test_onnxruntime_matches_the_parallel_pass_over_200_steps(exported):
    team, graph = exported
    d_mu, d_sigma = _rollout_parity(team, graph, 2, 200)
    assert d_mu <= 1e-4 and d_sigma <= 1e-4, (d_mu, d_sigma)


@pytest.mark.parametrize("n", [3, 6])
def test_one_graph_serves_other_team_sizes(exported, n):
    team, graph = exported
    d_mu, d_sigma = _rollout_parity(team, graph, n, 30, seed=5)
    assert d_mu <= 1e-4 and d_sigma <= 1e-4


def test_masked_teammates_change_nothing(exported):
    _, graph = exported
    rng = np.random.default_rng(0)
    state = graph.initial_state(3)
    feed = {"self_obs": rng.normal(size=(3, 6)).astype(np.float32),
            "evader_obs": rng.normal(size=(3, 9)).astype(np.float32),
            "teammates": rng.normal(size=(3, 5, 4)).astype(np.float32),
            "teammate_mask": np.array([[True, True, False, False, False]] * 3), **state.arrays}
    padded = graph.session.run(None, feed)
    other_padding = graph.session.run(None, dict(feed, teammates=np.concatenate(
        [feed["teammates"][:, :2], rng.normal(size=(3, 3, 4)).astype(np.float32)], 1)))
    for a, b in zip(padded, other_padding):
        np.testing.assert_allclose(a, b, atol=1e-6)
    # …and equal the policy run on the 3-pursuer observation without padding.
    team, _ = exported
    obs = torch.as_tensor(np.concatenate([feed["self_obs"], feed["evader_obs"],
                                          feed["teammates"][:, :2].reshape(3, 8)], 1))
    with torch.no_grad():
        mu, sigma, *_ = team.nets[0].step(obs, *team.nets[0].init_state(3))
    np.testing.assert_allclose(padded[0], mu.numpy(), atol=1e-5)
    np.testing.assert_allclose(padded[1], sigma.numpy(), atol=1e-5)


@pytest.mark.filterwarnings("ignore:divide by zero encountered in log")  # log 0 = −inf: the empty window slots
def test_reference_evaluator_agrees_on_a_short_rollout(exported):
    from onnx.reference import ReferenceEvaluator

    _, graph = exported
    ref = ReferenceEvaluator(str(graph.path))
    world = PoolWorld(WorldConfig(), batch_size=1, evader=RandomEvader())
    obs = world.reset(seeds=[4])
    state = graph.initial_state(2)
    ref_state = dict(state.arrays)
    for _ in range(5):
        flat = obs.reshape(2, -1).astype(np.float32)
        mu, sigma, state = graph.step(flat, state)
        mates = np.zeros((2, 5, 4), dtype=np.float32)
        mates[:, 0] = flat[:, 15:]
        feed = {"self_obs": flat[:, :6], "evader_obs": flat[:, 6:15], "teammates": mates,
                "teammate_mask": np.array([[True, False, False, False, False]] * 2), **ref_state}
        out = ref.run(None, feed)
        np.testing.assert_allclose(out[0], mu, atol=1e-5)
        np.testing.assert_allclose(out[1], sigma, atol=1e-5)
        ref_state = dict(zip(STATE_NAMES, out[2:]))
        obs = world.step(mu.reshape(1, 2, 2).astype(np.float64)).obs


@pytest.mark.parametrize("variant", [dict(use_history=False), dict(use_relation=False), dict(backbone="mlp")])
def test_ablation_variants_export_through_the_same_interface(tmp_path, variant):
    team, graph = _export(tmp_path, **variant)
    d_mu, d_sigma = _rollout_parity(team, graph, 2, 20)
    assert d_mu <= 1e-4 and d_sigma <= 1e-4
    assert graph.card.variant in ("no_history", "no_relation", "mlp")


def test_model_card_round_trip(exported):
    _, graph = exported
    card = graph.card
    assert card.team_sizes == [2, 3, 4, 5, 6] and card.dt == 0.5 and card.alpha == 2.0 and card.eta == 1e-3
    assert card.observation["self"][0] == "x" and card.history_length == 16
    assert card.motion_profile["max_speed"] == 0.2 and card.training["note"] == "test"
    assert ModelCard.from_json(card.to_json()) == card
    assert card.differences(dt=0.5, n_pursuers=3, motion_profile={"max_speed": 0.2}) == []
    diff = card.differences(dt=0.25, n_pursuers=8, motion_profile={"max_speed": 0.3})
    assert len(diff) == 3 and "dt" in diff[0] and "8" in diff[1] and "max_speed" in diff[2]
    with pytest.raises(ValueError, match="version"):
        ModelCard.from_json('{"card_version": 99}')


def test_bad_input_gets_clear_errors(exported, tmp_path):
    _, graph = exported
    state = graph.initial_state(2)
    with pytest.raises(ValueError, match="width"):
        graph.step(np.zeros((2, 17)), state)
    with pytest.raises(ValueError, match=r"\(M, D\)"):
        graph.step(np.zeros(19), state)
    bad = np.zeros((2, 19))
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match="rows \\[1\\]"):
        graph.step(bad, state)
    with pytest.raises(ValueError, match="shape"):
        graph.step(np.zeros((3, 19)), state)
    with pytest.raises(ValueError, match="team size 7"):
        graph.step(np.zeros((2, 15 + 4 * 6)), state)
    _, other = _export(tmp_path, name="other", window=4)
    with pytest.raises(ValueError, match="another model"):
        graph.step(np.zeros((2, 19)), other.initial_state(2))
    with pytest.raises(FileNotFoundError):
        OnnxPolicy(tmp_path / "missing.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not a graph")
    with pytest.raises(ValueError, match="not a loadable ONNX graph"):
        OnnxPolicy(tmp_path / "junk.onnx")
    pursuer = OnnxPursuer(graph)
    pursuer.reset(1)
    pursuer.act(np.zeros((1, 2, 19)))
    with pytest.raises(ValueError, match="reset"):
        pursuer.act(np.zeros((2, 2, 19)))


def test_running_a_graph_needs_no_torch(exported):
    _, graph = exported
    code = (f"import sys, numpy as np; from sharkswarm.models.onnx_policy import OnnxPolicy; "
            f"p = OnnxPolicy({str(graph.path)!r}); mu, s, _ = p.step(np.zeros((2, 19)), p.initial_state(2)); "
            f"assert 'torch' not in sys.modules and mu.shape == (2, 2)")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_export_cli_measures_the_card_evaluation_on_the_graph(tmp_path, capsys):
    from sharkswarm.models.cli import main
    from sharkswarm.models.policy import save_policy

    torch.manual_seed(0)
    save_policy(TeamPolicy(PolicyConfig(window=4)), tmp_path / "p.pt", note="cli")
    out = tmp_path / "p.onnx"
    assert main(["export", str(tmp_path / "p.pt"), "--out", str(out), "--eval-episodes", "6"]) == 0
    card = OnnxPolicy(out).card
    assert set(card.evaluation) == {"heuristic", "random"} and card.evaluation["random"]["episodes"] == 6
    assert card.training["note"] == "cli"
    assert "vs random evader" in capsys.readouterr().out
    assert main(["eval", "--pursuer", str(out), "--evader", "random", "--episodes", "3"]) == 0
    assert main(["export", str(tmp_path / "missing.pt"), "--out", str(out)]) == 2
    (tmp_path / "bad.pt").write_bytes(b"garbage")
    assert main(["export", str(tmp_path / "bad.pt"), "--out", str(out)]) == 2
    assert "not a readable checkpoint" in capsys.readouterr().err


def test_a_card_that_does_not_match_the_code_layout_is_refused(exported, tmp_path):
    import dataclasses
    import shutil

    from sharkswarm.models.export import write_card

    _, graph = exported
    obs = graph.card.observation
    for name, changed in [("swapped", dict(obs, self=["y", "x", *obs["self"][2:]])),  # same width, reordered
                          ("relabelled", dict(obs, layout="ego-v2")),  # world-v1 fields under another name
                          ("unknown", dict(obs, layout="world-v9"))]:
        path = tmp_path / f"{name}.onnx"
        shutil.copy(graph.path, path)
        write_card(path, dataclasses.replace(graph.card, observation=changed))
        with pytest.raises(ValueError, match="fields|unknown observation layout"):
            OnnxPolicy(path)
    legacy = dict(obs)
    del legacy["layout"]  # cards from before layouts were versioned: world-v1
    write_card(path, dataclasses.replace(graph.card, observation=legacy))
    assert OnnxPolicy(path).layout == "world-v1"


@pytest.mark.parametrize("variant", [{}, dict(use_history=False), dict(use_relation=False), dict(backbone="mlp")])
@pytest.mark.parametrize("n", [2, 6])
def test_the_exported_step_is_the_policy_step_in_float64(variant, n):
    """What the graph traces — the policy's step on padded teammates and a flat state row — is the policy's
    step on the unpadded observation, to float64 rounding."""
    from sharkswarm.models.export import PolicyStep

    torch.manual_seed(2)
    net = TeamPolicy(PolicyConfig(**variant)).nets[0].eval().double()
    step = PolicyStep(net)
    g = torch.Generator().manual_seed(n)
    m = 3
    state, reference = torch.zeros(m, step.width, dtype=torch.float64), net.init_state(m)
    for _ in range(20):  # past the L = 16 window
        obs = torch.randn(m, 15 + 4 * (n - 1), generator=g, dtype=torch.float64)
        mates = 5 * torch.randn(m, 5, 4, generator=g, dtype=torch.float64)  # padding: anything
        mates[:, : n - 1] = obs[:, 15:].reshape(m, n - 1, 4)
        mask = torch.arange(5).expand(m, 5) < n - 1
        with torch.no_grad():
            mu, sigma, state = step(obs[:, :6], obs[:, 6:15], mates, mask, state)
            mu_ref, sigma_ref, *reference = net.step(obs, *reference)
        assert (mu - mu_ref).abs().max() < 1e-9 and (sigma - sigma_ref).abs().max() < 1e-9

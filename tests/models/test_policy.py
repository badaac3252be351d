"""The Mamba policy: parallel pass == step-by-step deployment; ablations; team sizes; policy files."""

from pathlib import Path

import numpy as np
import pytest
import torch

from sharkswarm.models.policy import (LearnedPursuer, PolicyConfig, TeamPolicy, load_policy, save_policy)
from sharkswarm.sim.evaders import RandomEvader
from sharkswarm.sim.world import PoolWorld, WorldConfig

torch.set_num_threads(1)

VARIANTS = {"full": {}, "no_history": dict(use_history=False), "no_relation": dict(use_relation=False),
            "mlp": dict(backbone="mlp")}
# the strict reading of "no relation" (no teammate features anywhere): nothing for a teammate mask to hide
ALL_VARIANTS = {**VARIANTS, "no_relation_strict": dict(use_relation=False, temporal_teammates=False)}


def rollout_obs(n, steps, seed=0):
    """Observations (B, N, T, D) of a 200-step episode driven by random actions (no capture stop)."""
    world = PoolWorld(WorldConfig(n_pursuers=n, horizon=steps, capture_radius=1e-3), 2, RandomEvader())
    obs = [world.reset(seed)]
    rng = np.random.default_rng(seed)
    for _ in range(steps - 1):
        obs.append(world.step(rng.uniform(-2, 2, (2, n, 2))).obs)
    return torch.as_tensor(np.stack(obs, 2))


def stepped(team, obs):
    b, n, t, _ = obs.shape
    state = team.init_state(b, n)
    mus, sigmas = [], []
    for k in range(t):
        mu, sigma, state = team.step(obs[:, :, k], state)
        mus.append(mu)
        sigmas.append(sigma)
    return torch.stack(mus, 2), torch.stack(sigmas, 2)


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-10), (torch.float32, 1e-5)])
@pytest.mark.parametrize("variant", list(ALL_VARIANTS))
def test_parallel_pass_equals_deployment_steps(dtype, tol, variant):
    torch.manual_seed(0)
    team = TeamPolicy(PolicyConfig(**ALL_VARIANTS[variant])).to(dtype)
    obs = rollout_obs(2, 200).to(dtype)
    with torch.no_grad():
        mu_p, sigma_p = team(obs)
        mu_s, sigma_s = stepped(team, obs)
    assert mu_p.shape == (2, 2, 200, 2)
    assert (mu_p - mu_s).abs().max() <= tol and (sigma_p - sigma_s).abs().max() <= tol
    assert (mu_p.abs() <= 2.0).all() and (sigma_p >= 1e-3).all()
    assert mu_p[:, :, 50:].std() > 1e-3  # the outputs do depend on the observations


@pytest.mark.parametrize("n", [2, 4, 6])
def test_one_shared_network_serves_every_team_size(n):
    torch.manual_seed(0)
    team = TeamPolicy(PolicyConfig(window=4))
    obs = rollout_obs(n, 12).float()
    with torch.no_grad():
        mu_p, _ = team(obs)
        mu_s, _ = stepped(team, obs)
    assert mu_p.shape == (2, n, 12, 2) and torch.allclose(mu_p, mu_s, atol=1e-5)


def test_history_is_causal():
    torch.manual_seed(0)
    team = TeamPolicy(PolicyConfig(window=4))
    obs = rollout_obs(2, 20).float()
    changed = obs.clone()
    changed[:, :, 10:] += 0.5
    with torch.no_grad():
        a, b = team(obs)[0], team(changed)[0]
    assert torch.equal(a[:, :, :10], b[:, :, :10]) and not torch.allclose(a[:, :, 10:], b[:, :, 10:])


@pytest.mark.parametrize("strict", [False, True])
def test_no_relation_sees_teammates_only_through_the_temporal_branch(strict):
    """use_relation=False keeps the mean teammate features in x_t; temporal_teammates=False drops them too."""
    torch.manual_seed(0)
    team = TeamPolicy(PolicyConfig(window=4, use_relation=False, temporal_teammates=not strict))
    obs = rollout_obs(2, 12).float()
    moved = obs.clone()
    moved[..., 15:] += 0.5  # every teammate feature
    with torch.no_grad():
        same = torch.equal(team(obs)[0], team(moved)[0])
    assert same == strict


def test_per_pursuer_networks():
    torch.manual_seed(0)
    team = TeamPolicy(PolicyConfig(window=4), shared=False, n_pursuers=2)
    assert len(team.nets) == 2
    obs = rollout_obs(2, 10).float()
    with torch.no_grad():
        assert torch.allclose(team(obs)[0], stepped(team, obs)[0], atol=1e-5)
    with pytest.raises(ValueError, match="built for 2 pursuers"):
        team(rollout_obs(3, 5).float())


def test_policy_file_round_trip_and_errors(tmp_path):
    team = TeamPolicy(PolicyConfig(window=4))
    save_policy(team, tmp_path / "p.pt", note="x")
    loaded = load_policy(tmp_path / "p.pt")
    pursuer = LearnedPursuer(loaded)
    obs = rollout_obs(2, 3).numpy()[:, :, 0]
    pursuer.reset(2)
    assert pursuer.act(obs).shape == (2, 2, 2)
    with pytest.raises(FileNotFoundError):
        load_policy(tmp_path / "missing.pt")
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        load_policy(tmp_path / "bad.pt")
    torch.save({"format": "other"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a sharkswarm"):
        load_policy(tmp_path / "other.pt")


@pytest.mark.parametrize("field, value", [("hidden", 0), ("window", 2.0), ("attention_heads", 0), ("d_state", "16"),
                                         ("backbone", "lstm"), ("observation", "ego-v3"), ("use_history", 1),
                                         ("alpha", float("nan"))])
def test_a_bad_policy_config_field_is_refused_naming_it(field, value):
    with pytest.raises(ValueError, match=f"^policy config.{field}: "):
        PolicyConfig(**{field: value})


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="backbone"):
        PolicyConfig(backbone="lstm")
    with pytest.raises(ValueError, match="needs use_history or use_relation"):
        PolicyConfig(use_history=False, use_relation=False)
    with pytest.raises(ValueError, match="multiple of attention_heads"):
        PolicyConfig(hidden=66)


def test_step_exports_to_onnx(tmp_path):
    ort = pytest.importorskip("onnxruntime")
    torch.manual_seed(0)
    net = TeamPolicy(PolicyConfig()).nets[0].eval()

    class Step(torch.nn.Module):
        def __init__(self, policy):
            super().__init__()
            self.policy = policy

        def forward(self, obs, conv_state, ssm_state, window, valid):
            return self.policy.step(obs, conv_state, ssm_state, window, valid)

    names = ["obs", "conv_state", "ssm_state", "window", "valid"]
    state = list(net.init_state(2))  # exported for a team of two: the batch axis is the pursuers
    torch.onnx.export(Step(net), (torch.zeros(2, 19), *state), tmp_path / "step.onnx", dynamo=False,
                      opset_version=17, input_names=names,
                      output_names=["mu", "sigma", "conv_out", "ssm_out", "window_out", "valid_out"])
    session = ort.InferenceSession(str(tmp_path / "step.onnx"))
    obs = rollout_obs(2, 6).float()[0]  # (N=2, T, D): two pursuers of one episode
    onnx_state = [s.numpy() for s in state]
    torch_state = state
    for t in range(6):
        out = session.run(None, dict(zip(names, [obs[:, t].numpy(), *onnx_state])))
        with torch.no_grad():
            ref = net.step(obs[:, t], *torch_state)
        assert np.abs(out[0] - ref[0].numpy()).max() < 1e-5
        onnx_state, torch_state = out[2:], list(ref[2:])


@pytest.mark.parametrize("shared", [True, False])
def test_a_fork_continues_the_chosen_environments(shared):
    torch.manual_seed(0)
    team = TeamPolicy(PolicyConfig(window=4), shared=shared, n_pursuers=2).eval()
    obs = rollout_obs(2, 6).float().numpy()  # (2, 2, 6, D)
    pursuer = LearnedPursuer(team)
    for k in range(4):
        pursuer.act(obs[:, :, k])
    envs = np.array([1, 0, 1])
    fork = pursuer.fork(envs)
    for k in range(4, 6):  # the fork and the original go on independently and agree row for row
        np.testing.assert_allclose(fork.act(obs[envs, :, k]), pursuer.act(obs[:, :, k])[envs], atol=1e-6)
    assert LearnedPursuer(team).fork(envs).episodes is None  # before the first step: a fresh episode


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_training_forward_applies_the_teammate_mask_on_mixed_team_sizes(variant):
    torch.manual_seed(0)
    team = TeamPolicy(PolicyConfig(window=4, **VARIANTS[variant])).eval()
    small, large = rollout_obs(2, 12, seed=1), rollout_obs(4, 12, seed=2)  # (2, 2, T, 19), (2, 4, T, 27)
    width = large.shape[-1]
    padded = torch.cat([small, 50 * torch.randn(*small.shape[:3], width - small.shape[-1], dtype=small.dtype)], -1)
    obs = torch.cat([padded.flatten(0, 1), large.flatten(0, 1)]).float()  # (4 + 8, T, 27): one batch, two sizes
    mask = torch.tensor([[True, False, False]] * 4 + [[True, True, True]] * 8)
    net = team.nets[0]
    with torch.no_grad():
        mu, sigma = net(obs, mask)
        mu_t, _ = net(obs, mask[:, None, :].expand(-1, obs.shape[1], -1))  # per-step masks: the same
        alone_small, sigma_small = net(small.flatten(0, 1).float())
        alone_large, _ = net(large.flatten(0, 1).float())
        unmasked, _ = net(obs)
        team_mu, _ = team(padded.float(), mask[:4].reshape(2, 2, 3))
    torch.testing.assert_close(mu[:4], alone_small, atol=1e-5, rtol=0)
    torch.testing.assert_close(sigma[:4], sigma_small, atol=1e-5, rtol=0)
    torch.testing.assert_close(mu[4:], alone_large, atol=1e-5, rtol=0)
    torch.testing.assert_close(mu_t, mu, atol=1e-6, rtol=0)
    torch.testing.assert_close(team_mu[0], alone_small.reshape(2, 2, 12, 2)[0], atol=1e-5, rtol=0)
    assert (unmasked[:4] - alone_small).abs().max() > 1e-2  # without the mask the padding leaks in


REFERENCE = Path(__file__).parent / "data" / "policy_reference.pt"


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-10), (torch.float32, 2e-5)])
@pytest.mark.parametrize("variant", list(VARIANTS))
def test_outputs_equal_the_layer_by_layer_reference(dtype, tol, variant):
    """The folded computation (module docstring) on fixed weights gives the μ, σ that the network's layers
    applied one after the other gave (tests/models/data/policy_reference.pt, in float64): over whole
    trajectories, step by step, and on a batch of two team sizes behind the teammate mask."""
    ref = torch.load(REFERENCE, weights_only=False)
    case = ref[variant]
    team = TeamPolicy(PolicyConfig(**case["config"])).to(dtype).eval()
    team.load_state_dict({k: v.to(dtype) if v.is_floating_point() else v for k, v in case["state_dict"].items()})
    with torch.no_grad():
        got = {"": team(ref["obs"].to(dtype)), "step_": stepped(team, ref["obs"].to(dtype)),
               "masked_": team(ref["mixed_obs"].to(dtype), ref["mixed_mask"])}
    for prefix, (mu, sigma) in got.items():
        assert (mu.double() - case[prefix + "mu"]).abs().max() <= tol, prefix
        assert (sigma.double() - case[prefix + "sigma"]).abs().max() <= tol, prefix


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_active_steps_alone_give_the_same_outputs_and_gradients(variant):
    torch.manual_seed(0)
    team = TeamPolicy(PolicyConfig(window=4, **VARIANTS[variant])).double()
    obs = rollout_obs(2, 12)
    ends = torch.tensor([[12, 5], [7, 1]])  # each trajectory's steps before its episode ended (B, N)
    active = torch.arange(12) < ends[..., None]
    weights = torch.randn(2, 2, 12, 2, dtype=torch.float64) * active[..., None]

    def loss_and_grads(**kw):
        team.zero_grad()
        mu, sigma = team(obs, **kw)
        loss = (weights * (mu + sigma.log())).sum()
        loss.backward()
        return mu, sigma, [p.grad.clone() for p in team.parameters()]

    mu, sigma, grads = loss_and_grads()
    mu_a, sigma_a, grads_a = loss_and_grads(active=active)
    torch.testing.assert_close(mu_a[active], mu[active], atol=1e-12, rtol=0)
    torch.testing.assert_close(sigma_a[active], sigma[active], atol=1e-12, rtol=0)
    assert (mu_a[~active] == 0).all() and (sigma_a[~active] == 1).all()
    for g, g_a in zip(grads, grads_a):
        torch.testing.assert_close(g_a, g, atol=1e-10, rtol=1e-8)

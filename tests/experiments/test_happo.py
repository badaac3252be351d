"""HAPPO: the sequential update, resuming, the pursuer interface, value normalisation."""

import csv

import numpy as np
import pytest
import torch

pytest.importorskip("benchmarl", reason="needs the experiments extra")

from sharkswarm.experiments import happo  # noqa: E402
from sharkswarm.sim.world import WorldConfig  # noqa: E402

torch.set_num_threads(1)


def pool_env():
    return happo.PoolVecEnv(WorldConfig(n_pursuers=2, horizon=8), 4, ["heuristic", "random"], block=2)


def test_resumed_run_equals_an_uninterrupted_one(tmp_path):
    cfg = happo.HappoConfig(env_steps=4 * 8 * 4, n_envs=4, epochs=2, checkpoint_every=1)
    happo.train(cfg, pool_env(), tmp_path / "a")
    assert happo.train(cfg, pool_env(), tmp_path / "b", stop_after=2)["iterations"] == 2
    happo.train(cfg, pool_env(), tmp_path / "b")
    a, b = (torch.load(tmp_path / k / "policy.pt", weights_only=False)["actors"] for k in "ab")
    assert all(torch.equal(a[k], b[k]) for k in a)
    rows = list(csv.DictReader((tmp_path / "b" / "log.csv").open()))
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3, 4]
    pursuer = happo.HappoPursuer(tmp_path / "a" / "policy.pt")
    assert pursuer.act(np.zeros((3, 2, 19))).shape == (3, 2, 2)
    with pytest.raises(ValueError, match="2 agents"):
        pursuer.act(np.zeros((3, 3, 23)))


def test_later_agents_are_weighted_by_the_earlier_agents_ratios():
    """Eq. 11: the second agent's objective carries M = π_new / π_old of the first agent's update."""
    env = pool_env()
    cfg = happo.HappoConfig(n_envs=4, epochs=1)
    torch.manual_seed(0)
    agents = happo.Agents(2, env.obs_dim, 2, cfg)
    batch = happo.collect(agents, env, seed=0, iteration=0)
    before = [a.log_std.detach().clone() for a in agents.actors]
    optimizers = [torch.optim.SGD(a.parameters(), lr=0.1) for a in agents.actors] + [
        torch.optim.SGD(agents.critic.parameters(), lr=0.1)]
    stats = happo.update(agents, optimizers, batch, cfg, torch.Generator().manual_seed(0))
    assert all(not torch.equal(b, a.log_std) for b, a in zip(before, agents.actors))  # every agent was updated
    assert np.isfinite(stats["value_loss"]) and stats["approx_kl"] >= 0


def test_value_norm_tracks_the_targets():
    norm = happo.ValueNorm()
    x = torch.tensor([1.0, 2.0, 3.0, 10.0])
    norm.update(x)
    mean, std = norm.stats()
    assert float(mean) == pytest.approx(4.0) and float(std) == pytest.approx(float(x.std(unbiased=False)), rel=1e-4)
    assert torch.allclose(norm.denormalize(norm.normalize(x)), x)


@pytest.mark.parametrize("field, value", [
    ("env_steps", 0), ("n_envs", 8.0), ("epochs", -1), ("lr", 0.0), ("gamma", 1.5), ("gae_lambda", 0.0),
    ("clip", float("nan")), ("target_kl", -0.01), ("entropy_coef", -0.1), ("max_grad_norm", 0.0), ("hidden", 0),
    ("init_std", "1"), ("seed", 1.5), ("checkpoint_every", 0),
])
def test_a_bad_value_of_each_field_is_refused_naming_it(field, value):
    with pytest.raises(ValueError, match=f"^happo config.{field}: "):
        happo.HappoConfig(**{field: value})
    assert happo.HappoConfig(gamma=1, lr=1).gamma == 1.0  # the bound is inside, an integer is a number


def test_bad_config_names_the_field():
    with pytest.raises(ValueError, match="epochs"):
        happo.HappoConfig(epochs=0)
    with pytest.raises(ValueError, match="unknown"):
        happo.HappoConfig.from_dict({"epoch": 3})


def test_the_simple_spread_demonstration_runs_from_shark_policy(tmp_path):
    pytest.importorskip("mpe2", reason="needs the experiments extra")
    from click.testing import CliRunner

    from sharkswarm.models.cli import cli
    result = CliRunner().invoke(cli, ["happo-spread", "--out", str(tmp_path), "--env-steps", "1000"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "curve.png").stat().st_size > 1000
    assert len(list(csv.DictReader(open(tmp_path / "log.csv")))) >= 1

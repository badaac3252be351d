"""The learned (DDPG) evader: its update rules, a resumable training run, the ONNX graph and `learned`."""

import csv
import json

import numpy as np
import pytest
import torch

from sharkswarm.models import ddpg_evader as dd
from sharkswarm.models.export import export_evader
from sharkswarm.models.shipped import SHIPPED_PURSUER
from sharkswarm.sim.evaders import LearnedEvader, make_evader
from sharkswarm.sim.observation import EVADER_OBS_DIM
from sharkswarm.sim.world import PoolWorld, WorldConfig

torch.set_num_threads(1)


class BowlCritic(torch.nn.Module):
    """Q(s, a) = −‖a − a*‖²: its gradient in a points at a*."""

    def __init__(self, best):
        super().__init__()
        self.best = torch.as_tensor(best, dtype=torch.float32)

    def forward(self, obs, action):
        return -(action - self.best).square().sum(-1)


def test_actor_step_moves_the_action_up_the_critic_gradient():
    torch.manual_seed(0)
    actor = dd.Actor(hidden=16)
    obs = torch.randn(64, EVADER_OBS_DIM)
    critic = BowlCritic([1.0, -0.5])
    optimizer = torch.optim.SGD(actor.parameters(), lr=1e-2)
    before = actor(obs).detach()
    action = before.clone().requires_grad_(True)
    critic(obs, action).sum().backward()
    q_before = dd.actor_step(actor, optimizer, critic, obs)
    moved = actor(obs).detach() - before
    # a small step: the actions move along ∇_a Q on average, and Q rises
    assert (moved * action.grad).sum() > 0
    assert critic(obs, actor(obs)).mean().item() > q_before
    for _ in range(300):
        dd.actor_step(actor, optimizer, critic, obs)
    assert torch.allclose(actor(obs).mean(0), critic.best, atol=0.05)


def test_critic_step_fits_the_bootstrapped_target_and_soft_update_averages():
    torch.manual_seed(0)
    critic, target_critic, actor = dd.Critic(16), dd.Critic(16), dd.Actor(16)
    obs, action = torch.randn(32, EVADER_OBS_DIM), torch.rand(32, 2) * 4 - 2
    reward, terminal = torch.randn(32), (torch.rand(32) < 0.3).float()
    batch = (obs, action, reward, torch.randn(32, EVADER_OBS_DIM), terminal)
    optimizer = torch.optim.Adam(critic.parameters(), lr=1e-2)
    first = dd.critic_step(critic, optimizer, actor, target_critic, batch, gamma=0.9)
    for _ in range(200):
        last = dd.critic_step(critic, optimizer, actor, target_critic, batch, gamma=0.9)
    assert last < 0.05 * first
    # a terminal transition's target is its reward alone
    with torch.no_grad():
        target = reward + 0.9 * (1 - terminal) * target_critic(batch[3], actor(batch[3]))
    assert torch.equal(target[terminal == 1], reward[terminal == 1])
    before = [p.clone() for p in target_critic.parameters()]
    dd.soft_update(critic, target_critic, tau=0.25)
    for b, p, t in zip(before, critic.parameters(), target_critic.parameters()):
        assert torch.allclose(t, 0.75 * b + 0.25 * p)


def test_replay_buffer_wraps_around():
    buffer = dd.ReplayBuffer(5)
    for k in range(3):
        rows = np.full((2, EVADER_OBS_DIM), k, np.float32)
        buffer.add(rows, np.zeros((2, 2)), np.full(2, k), rows, np.zeros(2))
    assert len(buffer) == 5 and buffer.pos == 1 and buffer.full
    assert buffer.reward.tolist() == [2, 0, 1, 1, 2]  # the oldest row was overwritten


def test_evader_reward_terms():
    cfg = dd.EvaderTrainConfig()
    world = PoolWorld(WorldConfig(), 2, dd.CommandedEvader())
    world.reset([0, 1])
    world.state.pos[:] = [[0.0, 0.0], [1.0, 0.0], [0.0, 0.5]]  # evader 0.5 m from pursuer 0
    world.state.pos[1, 2] = [1.95, 0.0]  # environment 1: the evader at the wall
    r = dd.evader_reward(world, cfg, np.array([False, True]))
    assert r[0] == pytest.approx(0.35 * 0.5)
    assert r[1] < -12  # caught, and at the wall


def test_tiny_training_resumes_exports_and_runs_as_learned(tmp_path):
    overrides = ["steps=40", "learning_starts=10", "eval_every=20", "eval_episodes=4", "envs=4",
                 "batch_size=16", "buffer_size=500", "hidden=16", "horizon=10"]
    cfg = dd.make_evader_config(overrides)
    dd.train_evader(cfg, tmp_path / "run", progress=False)
    rows = list(csv.DictReader((tmp_path / "run" / "log.csv").open()))
    assert [int(r["step"]) for r in rows] == [20, 40]
    assert {"capture_intercept", "capture_pure_pursuit", "cpu_s"} <= set(rows[0])
    assert "code_version" in json.loads((tmp_path / "run" / "config.json").read_text())
    # resuming a finished run changes nothing; a different config is refused
    first = dd.load_evader(tmp_path / "run" / "evader.pt")[0].state_dict()
    dd.train_evader(cfg, tmp_path / "run", progress=False)
    assert all(torch.equal(v, dd.load_evader(tmp_path / "run" / "evader.pt")[0].state_dict()[k])
               for k, v in first.items())
    with pytest.raises(ValueError, match="another config"):
        dd.train_evader(dd.make_evader_config(overrides + ["seed=2"]), tmp_path / "run", progress=False)
    dd.train_evader(dd.make_evader_config(overrides + ["steps=60"]), tmp_path / "run", progress=False)  # longer
    assert [int(r["step"]) for r in csv.DictReader((tmp_path / "run" / "log.csv").open())] == [20, 40, 60]
    # a self-play round continues the run's learners (actor, critic, targets) against other opponents
    round2 = dd.make_evader_config(overrides + [f"init_evader={tmp_path / 'run' / 'checkpoint.pt'}",
                                                "learning_starts=0", "critic_warmup=100", "pursuers=intercept"])
    dd.train_evader(round2, tmp_path / "round2", progress=False)
    last = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)["actor"]
    continued = dd.load_evader(tmp_path / "round2" / "evader.pt")[0].state_dict()
    assert all(torch.equal(v, continued[k]) for k, v in last.items())  # warm-up: the actor as the run left it
    card = export_evader(tmp_path / "run" / "best.pt", tmp_path / "evader.onnx", eval_episodes=4)
    assert card.role == "evader" and card.observation["layout"] == "evader-v1"
    assert set(card.evaluation["capture_rate"]) == {"intercept", "pure_pursuit"}
    evader = make_evader(f"learned:{tmp_path / 'evader.onnx'}")
    assert isinstance(evader, LearnedEvader)


def test_evader_graph_matches_torch_over_200_steps(tmp_path):
    torch.manual_seed(3)
    actor = dd.Actor(hidden=32)
    dd.save_evader(actor, tmp_path / "e.pt")
    export_evader(tmp_path / "e.pt", tmp_path / "e.onnx", eval_episodes=0)
    graph = LearnedEvader(tmp_path / "e.onnx")
    torch_evader = dd.ActorEvader(actor)
    world = PoolWorld(WorldConfig(horizon=200, capture_radius=0.01), 3, torch_evader)
    world.reset([5, 6, 7])
    worst = 0.0
    for _ in range(200):
        worst = max(worst, float(np.abs(graph.act(world) - torch_evader.act(world)).max()))
        world.step(np.zeros((3, 2, 2)))
    assert worst <= 1e-4


def test_bad_evader_files_and_names(tmp_path):
    with pytest.raises(FileNotFoundError):
        make_evader(f"learned:{tmp_path / 'missing.onnx'}")
    (tmp_path / "junk.onnx").write_bytes(b"not a graph")
    with pytest.raises(ValueError, match="not a loadable ONNX graph"):
        make_evader(f"learned:{tmp_path / 'junk.onnx'}")
    with pytest.raises(ValueError, match="is a pursuer policy"):
        make_evader(f"learned:{SHIPPED_PURSUER}")
    with pytest.raises(ValueError, match="unknown evader"):
        make_evader("shark")
    with pytest.raises(ValueError, match=r"evader training config: unknown key\(s\) \['stpes'\] \(did you mean 'steps'\?\)"):
        dd.make_evader_config(["stpes=3"])
    with pytest.raises(ValueError, match="not a sharkswarm-ddpg-evader"):
        torch.save({"x": 1}, tmp_path / "x.pt")
        dd.load_evader(tmp_path / "x.pt")


def test_critic_warmup_keeps_a_started_actor(tmp_path):
    torch.manual_seed(1)
    start = dd.Actor(hidden=16)
    dd.save_evader(start, tmp_path / "start.pt")
    cfg = dd.make_evader_config(["steps=12", "learning_starts=0", "critic_warmup=100", "eval_every=12",
                                 "eval_episodes=2", "envs=2", "batch_size=8", "buffer_size=100", "hidden=16",
                                 "horizon=6", f"init_evader={tmp_path / 'start.pt'}"])
    dd.train_evader(cfg, tmp_path / "run", progress=False)
    trained, _ = dd.load_evader(tmp_path / "run" / "evader.pt")
    assert all(torch.equal(v, trained.state_dict()[k]) for k, v in start.state_dict().items())


@pytest.mark.parametrize("field, value", [("n_pursuers", 1), ("n_pursuers", 7), ("pursuers", ""), ("horizon", 0)])
def test_a_bad_evader_training_config_field_is_refused_naming_it(field, value):
    with pytest.raises(ValueError, match=f"^evader training config.{field}: "):
        dd.EvaderTrainConfig(**{field: value})

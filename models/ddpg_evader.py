"""The learned evader: DDPG (paper, Implementation Details: "the evader strategy is pre-trained using DDPG").

One file, top to bottom, in the manner of CleanRL's ddpg_continuous_action.py. The paper says
no more than the method's name; what is built here:

  actor   μ(s) = α · tanh(MLP(s)), deterministic; critic Q(s, a) = MLP([s, a]); each with a
          target copy updated by Polyak averaging θ' ← τ θ + (1 − τ) θ';
  data    B pool worlds stepped in lockstep (episodes end on capture or at the horizon), the
          evader acting a = clip(μ(s) + ε, −α, α), ε ~ N(0, (σ_explore α)²); every transition of
          a still-running episode goes into a FIFO replay buffer;
  update  y = r + γ (1 − terminal) Q'(s', μ'(s'))  (a horizon cut-off is not terminal),
          critic: MSE(Q(s, a), y); actor: maximise Q(s, μ(s)); `updates_per_step` minibatch
          steps per lockstep of the B worlds;
  input   the evader's own observation "evader-v1" (sim/observation.py `evader_observations`:
          its pose, the two nearest pursuers and the pursuers' centroid in its body frame);
  reward  r_e = w_d · min_i ‖x_i − x_e‖ − R_cap · [captured this step] − r_safe(x_e): the
          pursuers' terms (sim/reward.py) turned round — keep away from the nearest pursuer,
          never be caught, and stay off the walls (where the evader gets cornered).

The opponents are pursuers frozen while the evader trains, taken in turn per episode batch:
heuristics (`intercept`, `pure_pursuit`) or pursuer policy files (.pt/.onnx). Alternating
this with training the pursuers against the result (`shark-policy train evader=learned:…`)
is the small self-play loop of docs/results.md — an addition to the paper.

Logs one CSV row per evaluation, checkpoints for resuming, keeps the best actor by its
evaluation (mean capture rate of the opponents against it, lower is better).
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
from torch import nn

from .. import fields
from ..fields import NonEmpty, NonNegativeFloat, NonNegativeInt, PositiveFloat, PositiveInt, Range
from ..sim.motion import ACTION_BOUND
from ..sim.observation import EVADER_OBS_DIM, evader_observations
from ..sim.reward import CAPTURE_REWARD, DISTANCE_WEIGHT, boundary_distance, safety_penalty
from ..sim.world import PoolWorld, TeamSize, WorldConfig
from ..version import code_version
from .evaluate import episode_seeds, make_pursuer, pursuer_actions

EVADER_FORMAT = "sharkswarm-ddpg-evader"
LOG_FIELDS = ["step", "transitions", "critic_loss", "actor_q", "wall_s", "cpu_s", "mean_capture_rate"]


@dataclass
class EvaderTrainConfig:
    n_pursuers: TeamSize = 2
    pursuers: Annotated[str, NonEmpty] = "intercept+pure_pursuit"  # opponents in turn ("+"-joined heuristics or policy files)
    envs: PositiveInt = 32  # B worlds stepped in lockstep
    steps: PositiveInt = 6000  # lockstep steps of the B worlds
    horizon: PositiveInt = 60  # control steps per episode (30 s)
    learning_starts: NonNegativeInt = 300  # lockstep steps of uniform random actions before learning
    critic_warmup: NonNegativeInt = 0  # then this many lockstep steps updating the critic only (a started actor keeps its skill)
    buffer_size: PositiveInt = 300_000
    batch_size: PositiveInt = 256
    updates_per_step: PositiveInt = 4
    gamma: Annotated[float, Range(gt=0, lt=1)] = 0.97  # per 0.5 s step: a horizon of ~16 s
    tau: Annotated[float, Range(gt=0, le=1)] = 0.005
    actor_lr: PositiveFloat = 3e-4
    critic_lr: PositiveFloat = 1e-3
    exploration_noise: NonNegativeFloat = 0.3  # σ of the Gaussian action noise, in units of α
    hidden: PositiveInt = 128
    distance_weight: float = DISTANCE_WEIGHT
    capture_penalty: float = CAPTURE_REWARD
    boundary_weight: float = 1.0
    seed: int = 1
    eval_every: PositiveInt = 500  # lockstep steps between evaluations
    eval_episodes: PositiveInt = 200
    # start from an evader file's actor, or a run's checkpoint.pt (actor, critic, targets and optimisers:
    # a self-play round continues that run against new opponents, with a fresh replay buffer); "" = fresh
    init_evader: str = ""

    def __post_init__(self) -> None:
        fields.check(self, "evader training config")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def make_evader_config(overrides: list[str] = ()) -> EvaderTrainConfig:
    """The defaults ← `key=value` overrides, each read as its field's type."""
    where = "evader training config"
    return fields.from_table(EvaderTrainConfig, fields.overrides(overrides, EvaderTrainConfig, where), where)


def mlp(inputs: int, hidden: int, outputs: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inputs, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                         nn.Linear(hidden, outputs))


class Actor(nn.Module):
    """μ(s) = α tanh(MLP(s)): the evader's deterministic action from its observation (M, 18) → (M, 2)."""

    def __init__(self, hidden: int = 128, alpha: float = ACTION_BOUND):
        super().__init__()
        self.net, self.alpha = mlp(EVADER_OBS_DIM, hidden, 2), alpha

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.alpha * torch.tanh(self.net(obs))


class Critic(nn.Module):
    """Q(s, a) → (M,)."""

    def __init__(self, hidden: int = 128):
        super().__init__()
        self.net = mlp(EVADER_OBS_DIM + 2, hidden, 1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, action], -1)).squeeze(-1)


class ReplayBuffer:
    """FIFO transitions (s, a, r, s', terminal) in preallocated arrays."""

    def __init__(self, size: int):
        self.obs = np.zeros((size, EVADER_OBS_DIM), np.float32)
        self.next_obs = np.zeros((size, EVADER_OBS_DIM), np.float32)
        self.action = np.zeros((size, 2), np.float32)
        self.reward = np.zeros(size, np.float32)
        self.terminal = np.zeros(size, np.float32)
        self.size, self.pos, self.full = size, 0, False

    def __len__(self) -> int:
        return self.size if self.full else self.pos

    def add(self, obs, action, reward, next_obs, terminal) -> None:
        idx = (self.pos + np.arange(len(obs))) % self.size  # wraps around the end
        self.obs[idx], self.action[idx], self.reward[idx] = obs, action, reward
        self.next_obs[idx], self.terminal[idx] = next_obs, terminal
        self.full |= self.pos + len(obs) >= self.size
        self.pos = int((self.pos + len(obs)) % self.size)

    def sample(self, batch: int, rng: np.random.Generator) -> tuple[torch.Tensor, ...]:
        idx = rng.integers(0, len(self), batch)
        return tuple(torch.as_tensor(a[idx]) for a in (self.obs, self.action, self.reward, self.next_obs,
                                                      self.terminal))


class CommandedEvader:
    """The evader interface of sim/evaders.py with the action set from outside (the learner's)."""

    def __init__(self):
        self.action = None

    def reset(self, batch_size: int, seeds, config) -> None:
        self.action = np.zeros((batch_size, 2))

    def act(self, world) -> np.ndarray:
        return self.action


class ActorEvader:
    """A torch actor behind the evader interface (deterministic): evaluation during training."""

    def __init__(self, actor: Actor):
        self.actor = actor

    def reset(self, batch_size: int, seeds, config) -> None:
        pass

    @torch.no_grad()
    def act(self, world) -> np.ndarray:
        s = world.state
        obs = evader_observations(s.pos, s.vel, s.heading, world.config.n_pursuers)
        return self.actor(torch.as_tensor(obs, dtype=torch.float32)).double().numpy()


def critic_step(critic: Critic, optimizer, actor_target: Actor, critic_target: Critic, batch, gamma: float) -> float:
    """One critic step on MSE(Q(s, a), y), y = r + γ (1 − terminal) Q'(s', μ'(s')) → the loss."""
    obs, action, reward, next_obs, terminal = batch
    with torch.no_grad():
        target = reward + gamma * (1.0 - terminal) * critic_target(next_obs, actor_target(next_obs))
    loss = (critic(obs, action) - target).square().mean()
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    return loss.item()


def actor_step(actor: Actor, optimizer, critic: nn.Module, obs: torch.Tensor) -> float:
    """One actor step up the critic, ∇_θ Q(s, μ_θ(s)) (the critic's own weights are not stepped) → mean Q."""
    q = critic(obs, actor(obs)).mean()
    optimizer.zero_grad()
    (-q).backward()
    optimizer.step()
    return q.item()


@torch.no_grad()
def soft_update(net: nn.Module, target: nn.Module, tau: float) -> None:
    """Polyak averaging θ' ← τ θ + (1 − τ) θ'."""
    for p, tp in zip(net.parameters(), target.parameters()):
        tp.lerp_(p, tau)


def evader_reward(world: PoolWorld, cfg: EvaderTrainConfig, captured_now: np.ndarray) -> np.ndarray:
    """r_e (B,) after a step (module docstring)."""
    s, n = world.state, world.config.n_pursuers
    nearest = np.linalg.norm(s.pos[:, :n] - s.pos[:, n:n + 1], axis=-1).min(axis=1)
    wall = safety_penalty(boundary_distance(s.pos[:, n]), world.config.half_size)
    return cfg.distance_weight * nearest - cfg.capture_penalty * captured_now - cfg.boundary_weight * wall


def opponents(cfg: EvaderTrainConfig) -> list[str]:
    return cfg.pursuers.split("+")


def capture_rates(evader, cfg: EvaderTrainConfig, seed: int, pursuers: list[str] | None = None) -> dict:
    """Deterministic trials: the fraction each opponent captures the evader in → {pursuer: rate}."""
    from .evaluate import rollout

    wcfg = WorldConfig(n_pursuers=cfg.n_pursuers, horizon=cfg.horizon)
    rates = {}
    for name in pursuers or opponents(cfg):
        world = PoolWorld(wcfg, cfg.eval_episodes, evader)
        rollout(make_pursuer(name, wcfg), world, episode_seeds(seed, cfg.eval_episodes))
        rates[name] = float(world.captured.mean())
    return rates


def save_evader(actor: Actor, path: Path, **metadata) -> None:
    torch.save({"format": EVADER_FORMAT, "hidden": actor.net[0].out_features, "alpha": actor.alpha,
                "state_dict": actor.state_dict(), "metadata": metadata}, path)


def load_evader(path: str | Path) -> tuple[Actor, dict]:
    """The actor of an evader file (from save_evader) and its metadata; clear errors for anything else."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"evader file {str(path)!r} does not exist")
    try:
        data = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:
        raise ValueError(f"evader file {str(path)!r} is not a readable checkpoint ({type(err).__name__}: {err})")
    if not isinstance(data, dict) or data.get("format") != EVADER_FORMAT:
        raise ValueError(f"evader file {str(path)!r} is not a {EVADER_FORMAT} file")
    actor = Actor(data["hidden"], data["alpha"])
    actor.load_state_dict(data["state_dict"])
    return actor.eval(), data.get("metadata", {})


def train_evader(cfg: EvaderTrainConfig, out: str | Path, resume: bool = True, progress: bool = True) -> dict:
    """Train into `out` (config.json, log.csv, checkpoint.pt, evader.pt = last, best.pt = best evaluation)."""
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    actor, critic = Actor(cfg.hidden), Critic(cfg.hidden)
    actor_target, critic_target = copy.deepcopy(actor), copy.deepcopy(critic)
    actor_opt = torch.optim.Adam(actor.parameters(), lr=cfg.actor_lr, foreach=True)
    critic_opt = torch.optim.Adam(critic.parameters(), lr=cfg.critic_lr, foreach=True)
    learners = ((actor, "actor"), (critic, "critic"), (actor_target, "actor_target"),
                (critic_target, "critic_target"), (actor_opt, "actor_opt"), (critic_opt, "critic_opt"))
    if cfg.init_evader:
        start = torch.load(cfg.init_evader, map_location="cpu", weights_only=False) \
            if Path(cfg.init_evader).is_file() else None
        if isinstance(start, dict) and "critic" in start:  # a run's checkpoint: continue its learners
            for module, key in learners:
                module.load_state_dict(start[key])
        else:  # an evader file: its actor
            for module in (actor, actor_target):
                module.load_state_dict(load_evader(cfg.init_evader)[0].state_dict())
    buffer = ReplayBuffer(cfg.buffer_size)
    ckpt_path, log_path = out / "checkpoint.pt", out / "log.csv"
    step, best, cpu_before, episode = 0, float("inf"), 0.0, 0
    if resume and ckpt_path.exists():
        ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        if {**ckpt["config"], "steps": cfg.steps} != cfg.to_dict():  # only `steps` may grow (a longer run)
            raise ValueError(f"checkpoint {str(ckpt_path)!r} was trained with another config; use a new --out "
                             "(only steps may change on resuming)")
        for module, key in learners:
            module.load_state_dict(ckpt[key])
        buffer, rng = ckpt["buffer"], ckpt["rng"]
        torch.set_rng_state(ckpt["torch_rng"])
        step, best, cpu_before, episode = ckpt["step"], ckpt["best"], ckpt["cpu_s"], ckpt["episode"]
    provenance = {"config": cfg.to_dict(), "code_version": code_version()}
    (out / "config.json").write_text(json.dumps(provenance, indent=2) + "\n")
    if step == 0:
        with log_path.open("w", newline="") as f:
            csv.writer(f).writerow(LOG_FIELDS + [f"capture_{p}" for p in opponents(cfg)])
    t0, cpu0 = time.perf_counter(), time.process_time()
    wcfg = WorldConfig(n_pursuers=cfg.n_pursuers, horizon=cfg.horizon)
    evader = CommandedEvader()
    world = PoolWorld(wcfg, cfg.envs, evader)
    pursuers = [make_pursuer(name, wcfg) for name in opponents(cfg)]
    critic_loss = actor_q = float("nan")
    bar = tqdm(total=cfg.steps, initial=step, disable=not progress, desc="DDPG evader")
    pursuer, obs, p_obs = None, None, None
    while step < cfg.steps:
        if pursuer is None or world.done.all():  # a new batch of episodes, against the next opponent
            pursuer = pursuers[episode % len(pursuers)]
            seeds = np.random.SeedSequence([cfg.seed, 31_337, episode]).generate_state(cfg.envs, dtype=np.uint64)
            p_obs = world.reset(seeds)
            if hasattr(pursuer, "reset"):
                pursuer.reset(cfg.envs)
            s = world.state
            obs = evader_observations(s.pos, s.vel, s.heading, cfg.n_pursuers).astype(np.float32)
            episode += 1
        live = ~world.done
        if step < cfg.learning_starts:
            action = rng.uniform(-ACTION_BOUND, ACTION_BOUND, (cfg.envs, 2))
        else:
            with torch.no_grad():
                action = actor(torch.as_tensor(obs)).numpy().astype(np.float64)
            action = np.clip(action + rng.normal(0, cfg.exploration_noise * ACTION_BOUND, action.shape),
                             -ACTION_BOUND, ACTION_BOUND)
        evader.action = action
        result = world.step(pursuer_actions(pursuer, p_obs, world))
        p_obs = result.obs
        s = world.state
        next_obs = evader_observations(s.pos, s.vel, s.heading, cfg.n_pursuers).astype(np.float32)
        reward = evader_reward(world, cfg, result.terminated)
        buffer.add(obs[live], action[live], reward[live], next_obs[live], result.terminated[live])
        obs = next_obs
        step += 1
        bar.update(1)
        if step > cfg.learning_starts:
            for _ in range(cfg.updates_per_step):
                batch = buffer.sample(cfg.batch_size, rng)
                critic_loss = critic_step(critic, critic_opt, actor_target, critic_target, batch, cfg.gamma)
                if step > cfg.learning_starts + cfg.critic_warmup:
                    actor_q = actor_step(actor, actor_opt, critic, batch[0])
                    soft_update(actor, actor_target, cfg.tau)
                soft_update(critic, critic_target, cfg.tau)
        if step % cfg.eval_every == 0 or step == cfg.steps:
            actor.eval()
            rates = capture_rates(ActorEvader(actor), cfg, seed=50_000 + step)
            actor.train()
            mean_rate = float(np.mean(list(rates.values())))
            cpu_s = cpu_before + time.process_time() - cpu0
            with log_path.open("a", newline="") as f:
                csv.writer(f).writerow([step, len(buffer), critic_loss, actor_q, time.perf_counter() - t0, cpu_s,
                                        mean_rate, *rates.values()])
            if mean_rate < best:
                best = mean_rate
                save_evader(actor, out / "best.pt", step=step, capture_rates=rates, **provenance)
            torch.save(dict(config=cfg.to_dict(), actor=actor.state_dict(), critic=critic.state_dict(),
                            actor_target=actor_target.state_dict(), critic_target=critic_target.state_dict(),
                            actor_opt=actor_opt.state_dict(), critic_opt=critic_opt.state_dict(), buffer=buffer,
                            rng=rng, torch_rng=torch.get_rng_state(), step=step, best=best, cpu_s=cpu_s,
                            episode=episode), ckpt_path)
            pursuer = None  # an evaluation ends the running batch of episodes (resumable from here)
            bar.set_postfix(capture=f"{mean_rate:.2f}")
    bar.close()
    save_evader(actor, out / "evader.pt", step=step, **provenance)
    return dict(steps=step, best_capture_rate=best, wall_s=time.perf_counter() - t0)


"""HAPPO: heterogeneous-agent PPO (Kuba et al., "Trust Region Policy Optimisation in Multi-Agent
Reinforcement Learning", ICLR 2022, Algorithm 1 / Eq. 11), one file top to bottom in the manner of
CleanRL's ppo_continuous_action.py; no parameter sharing (one actor per agent), one centralised critic.

Per iteration:

  1. roll out E synchronous episodes of T steps (every environment starts together; one that ends
     early, by capture, stays ended and its later steps are masked out), actions a^i ~ N(μ^i(o^i), σ^i),
     clipped to the action bounds by the environment (the log-probability is the sampled action's),
  2. team reward r_t = Σ_i r_t^i; centralised value V(s_t) on s_t = [o_t^1, …, o_t^N] (the joint
     observation), value-normalised (MAPPO's ValueNorm: the critic predicts normalised returns, a
     running mean/std of the targets maps them back), GAE(γ, λ) with bootstrapping at the horizon
     (a time limit) and none after a termination,
  3. advantages normalised over the batch; a random permutation i_1 … i_N of the agents; M ← 1,
  4. for m = 1 … N: K epochs of agent i_m's clipped objective (Eq. 11)
         E[min(ρ^{i_m} M A, clip(ρ^{i_m}, 1 ± ε) M A)],  ρ^{i_m} = π^{i_m}_new(a^{i_m}) / π^{i_m}_old(a^{i_m}),
     where M = Π_{l<m} π^{i_l}_new / π^{i_l}_old is the ratio of the agents already updated this
     iteration (detached); an agent's epochs stop early once its KL(old ‖ new) exceeds `target_kl`
     (the paper's trust-region step limit δ as an early stop, since HAPPO clips instead of solving
     HATRPO's constrained step); then M ← M ρ^{i_m} with the updated policy,
  5. K epochs of the critic's squared error against the normalised GAE targets.

Environments (duck-typed): `n_envs`, `n_agents`, `obs_dim`, `action_dim`, `action_low`, `action_high`,
`horizon`, `reset(seed, iteration) -> obs (E, N, D)` and `step(actions (E, N, A)) -> (obs, rewards (E, N),
terminated (E,))`, plus `success()` → the fraction of this iteration's episodes that succeeded (or None).
`PoolVecEnv` is the pool world (sharkswarm.sim), `SpreadVecEnv` PettingZoo MPE's simple_spread (the
standard task of the demonstration: `shark-policy happo-spread --out DIR`).

Checkpoints every `checkpoint_every` iterations into OUT/checkpoint.pt and resumes from there;
logs one CSV row per iteration to OUT/log.csv; writes the actors to OUT/policy.pt at the end.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
from torch import nn

from .. import fields
from ..fields import NonNegativeFloat, PositiveFloat, PositiveInt, Range
from ..version import code_version

log = logging.getLogger(__name__)
LOG_FIELDS = ["iteration", "env_steps", "episode_return", "success_rate", "approx_kl", "value_loss",
              "wall_s", "cpu_s"]
CHECKPOINT = "checkpoint.pt"
UnitInterval = Annotated[float, Range(gt=0, le=1)]  # (0, 1]


@dataclass
class HappoConfig:
    env_steps: PositiveInt = 100_000  # the budget: environment steps (E × T per iteration; a partial iteration is not run)
    n_envs: PositiveInt = 80  # E
    epochs: PositiveInt = 20  # K (paper: 20)
    lr: PositiveFloat = 1e-3  # actors and critic (paper: 1e-3)
    gamma: UnitInterval = 0.99  # paper
    gae_lambda: UnitInterval = 0.95  # paper
    clip: UnitInterval = 0.2
    target_kl: PositiveFloat = 0.01  # the paper's δ, as each agent's early stop (module docstring)
    entropy_coef: NonNegativeFloat = 0.0
    max_grad_norm: PositiveFloat = 0.5
    hidden: PositiveInt = 64
    init_std: PositiveFloat = 1.0  # σ at the start (state-independent, learned per action dimension)
    seed: int = 1
    checkpoint_every: PositiveInt = 20  # iterations

    def __post_init__(self) -> None:
        fields.check(self, "happo config")

    @classmethod
    def from_dict(cls, data: dict) -> "HappoConfig":
        return fields.from_table(cls, data, "happo config")


# ---- value normalisation (MAPPO's ValueNorm) ----------------------------------------------------
class ValueNorm(nn.Module):
    """Running mean and variance of value targets (debiased exponential averages, β = 0.99999)."""

    def __init__(self, beta: float = 0.99999, epsilon: float = 1e-5):
        super().__init__()
        self.beta, self.epsilon = beta, epsilon
        for name in ("mean", "mean_sq", "debias"):
            self.register_buffer(name, torch.zeros((), dtype=torch.float64))

    @torch.no_grad()
    def update(self, targets: torch.Tensor) -> None:
        x = targets.double()
        self.mean.mul_(self.beta).add_(x.mean() * (1 - self.beta))
        self.mean_sq.mul_(self.beta).add_((x * x).mean() * (1 - self.beta))
        self.debias.mul_(self.beta).add_(1 - self.beta)

    def stats(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, std) of the targets seen so far; (0, 1) before any."""
        if self.debias <= 0:
            return torch.zeros((), dtype=torch.float64), torch.ones((), dtype=torch.float64)
        d = self.debias.clamp(min=self.epsilon)
        mean, mean_sq = self.mean / d, self.mean_sq / d
        return mean, (mean_sq - mean * mean).clamp(min=1e-2).sqrt()

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, std = self.stats()
        return ((x.double() - mean) / std).to(x.dtype)

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, std = self.stats()
        return (x.double() * std + mean).to(x.dtype)


# ---- networks ------------------------------------------------------------------------------------
def mlp(n_in: int, hidden: int, n_out: int, out_gain: float) -> nn.Sequential:
    """Two tanh hidden layers, orthogonal initialisation (CleanRL's layer_init)."""
    layers = [nn.Linear(n_in, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(), nn.Linear(hidden, n_out)]
    for layer, gain in zip(layers[::2], (2**0.5, 2**0.5, out_gain)):
        nn.init.orthogonal_(layer.weight, gain)
        nn.init.zeros_(layer.bias)
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """One agent's Gaussian policy: μ = MLP(o), σ a learned state-independent vector."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: int, init_std: float):
        super().__init__()
        self.mu = mlp(obs_dim, hidden, action_dim, 0.01)
        self.log_std = nn.Parameter(torch.full((action_dim,), float(np.log(init_std))))

    def dist(self, obs: torch.Tensor) -> torch.distributions.Normal:
        mu = self.mu(obs)
        return torch.distributions.Normal(mu, self.log_std.exp().expand_as(mu))


class Agents(nn.Module):
    """The N actors and the centralised critic V(s), s = the joint observation."""

    def __init__(self, n_agents: int, obs_dim: int, action_dim: int, cfg: HappoConfig):
        super().__init__()
        self.actors = nn.ModuleList([Actor(obs_dim, action_dim, cfg.hidden, cfg.init_std) for _ in range(n_agents)])
        self.critic = mlp(n_agents * obs_dim, cfg.hidden, 1, 1.0)
        self.value_norm = ValueNorm()

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """obs (..., N, D) → the critic's normalised V (...)."""
        return self.critic(obs.flatten(-2))[..., 0]


# ---- one iteration -------------------------------------------------------------------------------
@torch.no_grad()
def collect(agents: Agents, env, seed: int, iteration: int) -> dict:
    """Step 1: E synchronous episodes of T steps → the batch (tensors (T, E, …)), the episode returns."""
    obs = torch.as_tensor(env.reset(seed, iteration), dtype=torch.float32)
    low, high = env.action_low, env.action_high
    keys = ("obs", "actions", "logp", "rewards", "active", "terminal")
    steps = {k: [] for k in keys}
    ended = np.zeros(env.n_envs, dtype=bool)
    for _ in range(env.horizon):
        dists = [actor.dist(obs[:, i]) for i, actor in enumerate(agents.actors)]
        actions = torch.stack([d.sample() for d in dists], 1)  # (E, N, A)
        logp = torch.stack([d.log_prob(actions[:, i]).sum(-1) for i, d in enumerate(dists)], 1)  # (E, N)
        next_obs, rewards, terminated = env.step(np.clip(actions.numpy(), low, high))
        active = ~ended
        ended = ended | terminated
        for k, v in zip(keys, (obs, actions, logp, np.asarray(rewards).sum(-1) * active, active, terminated & active)):
            steps[k].append(torch.as_tensor(v, dtype=torch.float32))
        obs = torch.as_tensor(next_obs, dtype=torch.float32)
    batch = {k: torch.stack(v) for k, v in steps.items()}
    batch["last_obs"] = obs
    batch["truncated_end"] = torch.as_tensor(~ended, dtype=torch.float32)  # reached the horizon: bootstrap
    batch["episode_return"] = batch["rewards"].sum(0)
    return batch


@torch.no_grad()
def gae(agents: Agents, batch: dict, cfg: HappoConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """Step 2: advantages and (unnormalised) value targets (T, E), GAE(γ, λ) on the denormalised V."""
    values = agents.value_norm.denormalize(agents.value(batch["obs"]))
    last = agents.value_norm.denormalize(agents.value(batch["last_obs"])) * batch["truncated_end"]
    rewards, active, terminal = batch["rewards"], batch["active"], batch["terminal"]
    advantages = torch.zeros_like(rewards)
    running = torch.zeros_like(last)
    for t in reversed(range(rewards.shape[0])):
        # the next state's value: none after a termination; at the horizon the bootstrap value
        next_value = last if t == rewards.shape[0] - 1 else values[t + 1] * active[t + 1]
        next_value = next_value * (1 - terminal[t])
        continues = 0.0 if t == rewards.shape[0] - 1 else active[t + 1]
        delta = rewards[t] + cfg.gamma * next_value - values[t]
        running = (delta + cfg.gamma * cfg.gae_lambda * continues * running) * active[t]
        advantages[t] = running
    return advantages, advantages + values


def update(agents: Agents, optimizers: list, batch: dict, cfg: HappoConfig, generator: torch.Generator) -> dict:
    """Steps 3–5: the agents' sequential clipped updates in a random order, then the critic."""
    advantages, targets = gae(agents, batch, cfg)
    mask = batch["active"]
    count = mask.sum()
    adv_mean = (advantages * mask).sum() / count
    adv_std = (((advantages - adv_mean) ** 2 * mask).sum() / count).sqrt()
    adv = (advantages - adv_mean) / (adv_std + 1e-8)
    factor = torch.ones_like(adv)  # M: Π over the agents updated so far of π_new / π_old
    kls = []
    for i in torch.randperm(len(agents.actors), generator=generator).tolist():
        actor, optimizer = agents.actors[i], optimizers[i]
        obs_i, act_i, old_logp = batch["obs"][:, :, i], batch["actions"][:, :, i], batch["logp"][:, :, i]
        kl = torch.zeros(())
        for _ in range(cfg.epochs):
            dist = actor.dist(obs_i)
            log_ratio = dist.log_prob(act_i).sum(-1) - old_logp
            ratio = log_ratio.exp()
            surrogate = torch.min(ratio * factor * adv, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * factor * adv)
            loss = -((surrogate + cfg.entropy_coef * dist.entropy().sum(-1)) * mask).sum() / count
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(actor.parameters(), cfg.max_grad_norm)
            optimizer.step()
            with torch.no_grad():
                kl = (((ratio - 1) - log_ratio) * mask).sum() / count
            if kl > cfg.target_kl:
                break
        kls.append(float(kl))
        with torch.no_grad():  # M ← M ρ^{i_m}, with the updated policy
            factor = factor * (actor.dist(obs_i).log_prob(act_i).sum(-1) - old_logp).exp()
    agents.value_norm.update(targets[mask.bool()])
    normalised_targets = agents.value_norm.normalize(targets)
    critic_optimizer = optimizers[-1]
    for _ in range(cfg.epochs):
        value_loss = (((agents.value(batch["obs"]) - normalised_targets) ** 2) * mask).sum() / count
        critic_optimizer.zero_grad()
        value_loss.backward()
        nn.utils.clip_grad_norm_(agents.critic.parameters(), cfg.max_grad_norm)
        critic_optimizer.step()
    return dict(approx_kl=float(np.mean(kls)), value_loss=value_loss.item())


# ---- training ------------------------------------------------------------------------------------
def train(cfg: HappoConfig, env, out: str | Path, stop_after: int | None = None, provenance: dict | None = None) -> dict:
    """Train into `out` (config.json, log.csv, checkpoint.pt, policy.pt); resumes from out/checkpoint.pt.

    `stop_after` ends this call after that many iterations (checkpointed), as an interruption would.
    Returns the iterations done, the environment steps and the CPU seconds of the whole run.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    agents = Agents(env.n_agents, env.obs_dim, env.action_dim, cfg)
    optimizers = [torch.optim.Adam(a.parameters(), lr=cfg.lr, eps=1e-5) for a in agents.actors]
    optimizers.append(torch.optim.Adam(agents.critic.parameters(), lr=cfg.lr, eps=1e-5))
    generator = torch.Generator().manual_seed(cfg.seed)
    iterations = cfg.env_steps // (env.n_envs * env.horizon)
    if iterations < 1:
        raise ValueError(f"happo: env_steps {cfg.env_steps} is less than one iteration "
                         f"(n_envs × horizon = {env.n_envs * env.horizon})")
    start, cpu_before = 0, 0.0
    ckpt_path, log_path = out / CHECKPOINT, out / "log.csv"
    if ckpt_path.exists():
        ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        if ckpt["config"] != dataclasses.asdict(cfg):
            raise ValueError(f"checkpoint {str(ckpt_path)!r} was trained with another happo config")
        agents.load_state_dict(ckpt["agents"])
        for optimizer, state in zip(optimizers, ckpt["optimizers"]):
            optimizer.load_state_dict(state)
        torch.set_rng_state(ckpt["torch_rng"])
        generator.set_state(ckpt["generator"])
        start, cpu_before = ckpt["iteration"], ckpt["cpu_s"]
    (out / "config.json").write_text(json.dumps({"config": dataclasses.asdict(cfg), "code_version": code_version(),
                                                 **(provenance or {})}, indent=2) + "\n")
    t0, cpu0 = time.perf_counter(), time.process_time()

    def cpu_s() -> float:
        return cpu_before + time.process_time() - cpu0

    def checkpoint(iteration: int) -> None:
        torch.save(dict(config=dataclasses.asdict(cfg), agents=agents.state_dict(),
                        optimizers=[o.state_dict() for o in optimizers], torch_rng=torch.get_rng_state(),
                        generator=generator.get_state(), iteration=iteration, cpu_s=cpu_s()), ckpt_path)

    rows = list(csv.DictReader(log_path.open())) if start and log_path.exists() else []
    with log_path.open("w", newline="") as f:
        writer = csv.DictWriter(f, LOG_FIELDS)
        writer.writeheader()
        writer.writerows([r for r in rows if int(r["iteration"]) <= start])
        for it in range(start, iterations):
            if stop_after is not None and it - start >= stop_after:
                checkpoint(it)
                return dict(iterations=it, env_steps=it * env.n_envs * env.horizon, cpu_s=cpu_s())
            batch = collect(agents, env, seed=cfg.seed * 1_000_003 + it, iteration=it)
            stats = update(agents, optimizers, batch, cfg, generator)
            success = env.success()
            writer.writerow(dict(iteration=it + 1, env_steps=(it + 1) * env.n_envs * env.horizon,
                                 episode_return=float(batch["episode_return"].mean()),
                                 success_rate="" if success is None else success,
                                 wall_s=time.perf_counter() - t0, cpu_s=cpu_s(), **stats))
            f.flush()
            if (it + 1) % cfg.checkpoint_every == 0 or it + 1 == iterations:
                checkpoint(it + 1)
    torch.save({"format": "sharkswarm-happo", "config": dataclasses.asdict(cfg), "n_agents": env.n_agents,
                "obs_dim": env.obs_dim, "action_dim": env.action_dim, "actors": agents.actors.state_dict(),
                "observation": getattr(env, "observation", None)}, out / "policy.pt")
    return dict(iterations=iterations, env_steps=iterations * env.n_envs * env.horizon, cpu_s=cpu_s())


class HappoPursuer:
    """Trained HAPPO actors behind the pursuer interface of sim/pursuers.py: deterministic actions μ^i."""

    def __init__(self, path: str | Path):
        data = torch.load(path, map_location="cpu", weights_only=False)
        if not isinstance(data, dict) or data.get("format") != "sharkswarm-happo":
            raise ValueError(f"{str(path)!r} is not a HAPPO policy file")
        cfg = HappoConfig(**data["config"])
        self.actors = nn.ModuleList([Actor(data["obs_dim"], data["action_dim"], cfg.hidden, cfg.init_std)
                                     for _ in range(data["n_agents"])])
        self.actors.load_state_dict(data["actors"])
        self.name, self.observation = "happo", data["observation"]

    def reset(self, batch_size: int) -> None:
        pass

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        obs_t = torch.as_tensor(obs, dtype=torch.float32)
        if obs_t.shape[1] != len(self.actors):
            raise ValueError(f"HAPPO policy has {len(self.actors)} agents, the observations {obs_t.shape[1]}")
        return torch.stack([a.mu(obs_t[:, i]) for i, a in enumerate(self.actors)], 1).double().numpy()


# ---- environments --------------------------------------------------------------------------------
class PoolVecEnv:
    """E pool worlds stepped as one batch (sim/world.py); each iteration's blocks of environments play
    the training evaders in turn (`evaders`, as the M²GRPO trainer's groups take them)."""

    def __init__(self, config, n_envs: int, evaders: list[str], block: int = 10):
        from ..sim.evaders import make_evader
        from ..sim.motion import ACTION_BOUND
        from ..sim.observation import observation_dim
        from ..sim.world import PoolWorld

        self.config, self.n_envs, self.horizon = config, n_envs, config.horizon
        self.evader_names, self.block = list(evaders), block
        self._kinds = list(dict.fromkeys(self.evader_names))
        self._evaders = [make_evader(k) for k in self._kinds]
        self.world = PoolWorld(config, n_envs)
        self.n_agents, self.obs_dim, self.action_dim = config.n_pursuers, observation_dim(config.n_pursuers), 2
        self.action_low, self.action_high = -ACTION_BOUND, ACTION_BOUND
        self.observation = config.observation

    def reset(self, seed: int, iteration: int) -> np.ndarray:
        from ..sim.evaders import EvaderMix

        n_blocks = -(-self.n_envs // self.block)
        names = [self.evader_names[(iteration * n_blocks + k) % len(self.evader_names)] for k in range(n_blocks)]
        assignment = np.repeat([self._kinds.index(n) for n in names], self.block)[: self.n_envs]
        self.world.evader = EvaderMix(self._evaders, assignment)
        seeds = np.random.SeedSequence(seed).generate_state(self.n_envs, dtype=np.uint64)
        return self.world.reset(seeds)

    def step(self, actions: np.ndarray):
        result = self.world.step(actions)
        return result.obs, result.reward, result.terminated

    def success(self) -> float:
        return float(self.world.captured.mean())


class SpreadVecEnv:
    """E copies of PettingZoo MPE's simple_spread (mpe2), continuous actions, stepped one after another;
    the agents' rewards as the environment gives them (their sum is the team reward, as HARL reports)."""

    def __init__(self, n_envs: int, n_agents: int = 3, horizon: int = 25):
        from mpe2 import simple_spread_v4

        self.envs = [simple_spread_v4.parallel_env(N=n_agents, local_ratio=0.5, max_cycles=horizon,
                                                   continuous_actions=True) for _ in range(n_envs)]
        first = self.envs[0]
        self.agent_names = list(first.possible_agents)
        space = first.action_space(self.agent_names[0])
        self.n_envs, self.n_agents, self.horizon = n_envs, n_agents, horizon
        self.obs_dim, self.action_dim = first.observation_space(self.agent_names[0]).shape[0], space.shape[0]
        self.action_low, self.action_high = space.low, space.high

    def _stack(self, per_env: list[dict]) -> np.ndarray:
        return np.stack([[d[a] for a in self.agent_names] for d in per_env]).astype(np.float32)

    def reset(self, seed: int, iteration: int) -> np.ndarray:
        return self._stack([env.reset(seed=seed * 10_007 + k)[0] for k, env in enumerate(self.envs)])

    def step(self, actions: np.ndarray):
        obs, rewards = [], []
        for env, act in zip(self.envs, actions):
            o, r, _, _, _ = env.step({a: act[i] for i, a in enumerate(self.agent_names)})
            obs.append(o)
            rewards.append([r[a] for a in self.agent_names])
        return self._stack(obs), np.asarray(rewards), np.zeros(self.n_envs, dtype=bool)

    def success(self) -> None:
        return None


# HARL's HAPPO settings for MPE (harl/configs/algos_cfgs/happo.yaml: 20 rollout threads, lr 5e-4, 5 epochs,
# entropy 0.01, hidden 128, gain 0.01 output layer) within this file's HAPPO: the demonstration's config
SPREAD_DEMO = dict(n_envs=20, lr=5e-4, epochs=5, entropy_coef=0.01, hidden=128, target_kl=1.0, max_grad_norm=10.0,
                   init_std=0.5)


def plot_log(log_path: str | Path, png_path: str | Path, window: int = 20) -> None:
    """The team's episode return against the env steps (each iteration and a `window`-iteration mean)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(Path(log_path).open()))
    steps = np.array([float(r["env_steps"]) for r in rows])
    returns = np.array([float(r["episode_return"]) for r in rows])
    fig, ax = plt.subplots(figsize=(5, 3.4))
    ax.plot(steps, returns, lw=0.5, alpha=0.4, color="C0")
    if len(returns) >= window:
        ax.plot(steps[window - 1:], np.convolve(returns, np.ones(window) / window, mode="valid"), color="C0",
                label=f"HAPPO ({window}-iteration mean)")
        ax.legend(fontsize=8)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("episode return (team)")
    ax.set_title("HAPPO on MPE simple_spread (continuous, 3 agents)", fontsize=9)
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)


def spread_demo(out: Path, env_steps: int, seed: int) -> dict:
    """HAPPO on simple_spread with HARL's MPE settings: OUT/log.csv, OUT/curve.png; its final figures."""
    torch.set_num_threads(1)
    cfg = HappoConfig(**{**SPREAD_DEMO, "env_steps": env_steps, "seed": seed})
    figures = train(cfg, SpreadVecEnv(cfg.n_envs), out, provenance={"task": "simple_spread_v4 N=3 T=25"})
    plot_log(out / "log.csv", out / "curve.png")
    log.info("HAPPO on simple_spread: %s", figures)
    return figures

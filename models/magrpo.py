"""MAGRPO: multi-agent group relative policy optimisation (paper, Policy Improvement; Algorithm 1).

One file, top to bottom, in the manner of CleanRL's ppo_continuous_action.py. Per update:

  1. sample `groups` initial states; each is copied into G environments (a GRPO group),
  2. roll out T steps with the pursuers' policy, actions a ~ N(μ, σ² + ν²) (ν: exploration
     noise annealed linearly from noise_start to noise_end), clipped to [−α, α]² by the world,
  3. per-agent mean episode return R_g^i = Σ_t r_t^i / T (Algorithm 1) — or, with
     `returns = "reward_to_go"`, the per-step R_g,t^i = Σ_{t' ≥ t} γ^(t'−t) r_t'^i / T (γ = `discount`, 1 in
     the paper),
  4. group-normalised advantage A = (R − mean) / (std + τ) (Eq. 5), in one of two readings:
       "env"   — for each agent i across the G environments of its group (the paper's equation)
       "agent" — across the N agents within each environment (the paper's abstract),
     (with rewards-to-go at each step t separately),
  5. K epochs of PPO-clip (Eq. 6) against the frozen old policy (each epoch in `minibatches`
     gradient steps over random sets of whole trajectories), Adam, gradient-norm clipping;
     no value network, no GAE; with episode returns every step of an agent's trajectory shares
     its advantage. The ratio ρ is taken on the sampled action, or (`action_logp = "applied"`)
     on the action clipped to [−α, α]² as the world applies it.

Each update also logs why it learns or not: every reward term's share of the within-group
return variance that step 4 ranks (`variance_shares`), the pursuers' mean speed, the fraction
of training episodes that capture, the CPU time, and at each evaluation the success against
every evader of `eval_evaders`. Presets: `paper` (the paper's numbers), `scratch` (the
from-scratch recipe, docs/results.md), `default` (the planner-cloning recipe below), `tiny`.

Additions to steps 1–3 and the reward, off by default and all but `noise_correlation` on in
`scratch` (docs/results.md measures them): `discount` < 1 discounts the reward-to-go of step 3;
`start_screen` > 0 starts each group from the hardest of that many candidate initial states for
the current μ (`hard_starts`); `noise_correlation` > 0 makes ν persist across steps (`ar1_noise`);
`encirclement_weight` > 0 adds r_enc (sim/reward.py), which charges a team whose pursuers all come
at the evader from one side; `distance_lead` > 0 measures r_aux to the evader's point ahead.
Off in `scratch` too: `policy_average` > 0 evaluates and saves a moving average of the weights.

Optional warm start before step 1 (an addition to the paper; `bc_rounds` > 0, used by the
tuned `default` preset, not by `paper`): behaviour cloning of a heuristic pursuer
(sim/pursuers.py) or of the privileged look-ahead planner (sim/planner.py), DAgger-style.
With `bc_teacher = "rollout"` the planner continues with the policy being trained, so each
label is one step of policy improvement over the current policy and the DAgger rounds become
approximate policy iteration (start it from a trained policy, `init_policy`).
With `bc_screen` > 0 each round first runs the current μ from that many candidate starts and
begins its episodes from those it fails from (the labels go where the policy is wrong).
Round 0 rolls out the teacher with Gaussian action noise (state coverage); later rounds
roll out the policy's own μ with that noise; every visited state is labelled with the
teacher's action a*, the rounds' data are pooled, and μ is fitted by MSE(μ, a*) through the
parallel pass while σ is fitted by the Gaussian log-likelihood of a* around the (detached)
μ, so that σ starts at the imitation error instead of its random initial value. MAGRPO then
fine-tunes from the cloned policy.

`init_policy` starts from a policy file's weights (fine-tuning, e.g. the shipped policy), before
the warm start if there is one.

Logs one CSV row per update, plots the curves at the end, checkpoints for resuming.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import torch

from .. import fields
from ..fields import Fraction, NonEmpty, NonNegativeFloat, NonNegativeInt, PositiveFloat, PositiveInt, Range
from ..sim.evaders import EvaderMix, check_training_evader, learned_evader_graph, make_evader
from ..sim.planner import LookaheadPlanner
from ..sim.tracker_noise import MOCK_HIL
from ..sim.world import PoolWorld, StartLayout, TeamSize, WorldConfig
from ..version import code_version
from .evaluate import HEURISTIC_PURSUERS, episode_seeds, make_pursuer, pursuer_actions, rollout
from .policy import Episodes, LearnedPursuer, PolicyConfig, TeamPolicy, gaussian, load_policy, save_policy

CHECKPOINT = "checkpoint.pt"
ROLLOUT_TEACHER = "rollout"
BC_TEACHERS = (*HEURISTIC_PURSUERS, LookaheadPlanner.name, ROLLOUT_TEACHER)  # what bc_teacher may name
BC_LOG_FIELDS = ["round", "samples", "imitation_mse", "sigma", "eval_heuristic", "eval_random", "wall_s"]
REWARD_TERMS = ("capture", "distance", "safety", "encirclement")  # sim/reward.py
LOG_FIELDS = ["update", "evader", "mean_return", "success_rate", "objective", "approx_kl", "clip_fraction",
              "zero_std_fraction", "entropy", "noise_std", "wall_s", "steps_per_s",
              *(f"var_share_{term}" for term in REWARD_TERMS), "mean_speed", "cpu_s"]


def log_fields(cfg: "TrainConfig") -> list[str]:
    """log.csv's columns: LOG_FIELDS, then one eval_<evader> per evaluated evader."""
    return LOG_FIELDS + [f"eval_{name}" for name in cfg.eval_evaders]


@dataclass
class TrainConfig:
    n_pursuers: TeamSize = 2
    # Several team sizes (not in the paper; the shared network serves any): update u trains a team of
    # team_sizes[u % len(team_sizes)], in round(groups · n_pursuers / N) groups (at least one), so every
    # update plays about as many pursuer-steps; empty = n_pursuers only. Evaluations use n_pursuers.
    team_sizes: list[TeamSize] = field(default_factory=list)
    # the evader of the training episodes: one of sim/evaders.py's, or several joined by "+" (taken in
    # turn, see evader_turns; a name given twice gets twice the turns); "mixed" = "heuristic+random"
    evader: str = "mixed"
    # how the evaders take turns: one per "update", or one per "group" (the groups of each update take
    # them in turn, carrying on across updates, so that every update mixes them; not in the paper)
    evader_turns: Literal["update", "group"] = "update"
    group_size: PositiveInt = 10  # G: environments per group, all from one initial state
    groups: PositiveInt = 2  # groups per update (the paper: 1)
    # Hard starts (not in the paper): each group's initial state is the hardest of this many candidates
    # for the current deterministic policy against that group's evader (uncaught, then caught latest);
    # 0 = uniform initial states (the paper's)
    start_screen: NonNegativeInt = 0
    updates: PositiveInt = 100  # E: episodes of Algorithm 1
    horizon: PositiveInt = 40  # T: steps per training episode
    capture_credit: Literal["capturer", "team"] = "capturer"  # r_cap to the capturer(s) or to the whole "team" (WorldConfig)
    boundary_weight: NonNegativeFloat = 1.0  # scale of r_safe (WorldConfig; the paper: 1)
    distance_reward: Literal["own", "nearest"] = "own"  # r_aux from each pursuer's own distance (the paper) or the team's nearest
    encirclement_weight: NonNegativeFloat = 0.0  # w_enc of r_enc, the team's one-sidedness (WorldConfig; not in the paper)
    distance_lead: NonNegativeFloat = 0.0  # s: r_aux to the evader's point this far ahead (WorldConfig; not in the paper)
    # the training episodes' start layout (WorldConfig.start), or several taken in turn: update u plays
    # start[(u // len(team_sizes)) % len(start)], so that every team size meets every layout
    start: Annotated[list[StartLayout], NonEmpty] = field(default_factory=lambda: ["uniform"])
    # the pursuers observe through the mock pool's measured tracker degradation (sim/tracker_noise.py), its
    # noise and dropout rate times this; 0 = the true poses
    tracker_noise: NonNegativeFloat = 0.0
    contact: bool = False  # robots are bodies that cannot pass through each other (WorldConfig.contact)
    # what the group-normalised advantage (Eq. 5) is computed from: the per-agent mean episode
    # return R̄ (Algorithm 1, one advantage per trajectory) or the per-step reward-to-go
    # Σ_{t' ≥ t} r_t' / T, normalised over the group at each step
    returns: Literal["episode", "reward_to_go"] = "episode"
    # γ of the reward-to-go, Σ_{t' ≥ t} γ^(t'−t) r_t' / T: below 1 a capture counts for more the sooner
    # it comes (not in the paper's MAGRPO, which sums undiscounted; its baselines use 0.99); 1 = the sum
    discount: Annotated[float, Range(gt=0, le=1)] = 1.0
    # the action whose log-probability enters the ratio ρ: the Gaussian "sampled" one, or the one
    # the world "applied" (clipped to [−α, α]², which is also what is stored and replayed)
    action_logp: Literal["sampled", "applied"] = "sampled"
    epochs: PositiveInt = 4  # K
    minibatches: PositiveInt = 1  # gradient steps per epoch, each on a random 1/minibatches of the environments
    lr: PositiveFloat = 1e-3
    anneal_lr: bool = False  # lr falls linearly to 0 over the updates (as CleanRL's PPO); False: constant
    # β of an exponential moving average of the policy's weights, θ̄ ← β θ̄ + (1 − β) θ after every update
    # (Polyak averaging; not in the paper): the periodic evaluations, best.pt and policy.pt are θ̄, while
    # the episodes are still played by θ; 0 = off (the policy itself is evaluated and saved)
    policy_average: Fraction = 0.0
    clip: Annotated[float, Range(gt=0, lt=1)] = 0.2  # ε
    max_grad_norm: float = 0.5
    tau: PositiveFloat = 1e-4  # τ of Eq. 5
    advantage: Literal["env", "agent"] = "env"  # "env" or "agent" (see the module docstring)
    noise_start: NonNegativeFloat = 0.5
    noise_end: NonNegativeFloat = 0.0
    # ρ of the exploration noise ν across steps: ν_t = ν (ρ ξ_{t−1} + √(1 − ρ²) ε_t), so every step keeps
    # the marginal N(μ, σ² + ν²) while the noise persists ~1/(1 − ρ) steps (a swim in one direction
    # instead of a jitter; SB3's gSDE has the same aim); 0 = independent per step. Not in the paper.
    noise_correlation: Fraction = 0.0
    shared: bool = True  # one network for all pursuers (False: one per pursuer)
    seed: int = 1
    eval_every: NonNegativeInt = 20  # updates between evaluations (0: only at the end)
    eval_episodes: PositiveInt = 100
    eval_horizon: PositiveInt = 60
    eval_evaders: Annotated[list[str], NonEmpty] = field(default_factory=lambda: ["heuristic", "random"])  # evaluated each time
    checkpoint_every: NonNegativeInt = 50  # updates between checkpoints (0: only at the end)
    plot: bool = True  # draw log.csv's curves into curves.png at the end (about a second of matplotlib)
    # Warm start by behaviour cloning (module docstring); bc_rounds = 0 switches it off.
    bc_rounds: NonNegativeInt = 0  # DAgger rounds: 0 teacher's rollouts, then the policy's own
    # a heuristic pursuer of sim/pursuers.py, "planner" (sim/planner.py) or "rollout" (the planner
    # continuing with the policy being trained: policy improvement by rollout; start it from init_policy)
    bc_teacher: Literal[BC_TEACHERS] = "intercept"
    bc_envs: PositiveInt = 256  # environments per round (half against each evader)
    bc_noise: NonNegativeFloat = 0.3  # action noise of the rollouts (state coverage)
    bc_updates: PositiveInt = 150  # Adam steps per round on the pooled data
    bc_batch: PositiveInt = 64  # trajectories per step
    bc_lr: PositiveFloat = 1e-3
    # Hard-state focus: each round, screen this many candidate initial states (per evader, at
    # least its environments) with the current policy and start the round's environments from
    # those it fails from first; 0 = uniform starts.
    bc_screen: NonNegativeInt = 0
    # Fine-tuning: start from this policy file's weights (same architecture) instead of from
    # scratch; a warm start, if any, then continues from them; "" = off.
    init_policy: str = ""
    policy: PolicyConfig = field(default_factory=PolicyConfig)

    def __post_init__(self) -> None:
        fields.check(self, "training config")
        world_config(self)  # the world these fields make
        if self.team_sizes and not self.shared:
            raise ValueError("team_sizes needs shared = true (one network serves every team size)")
        for name in training_evaders(self):
            check_training_evader(name, "evader")
        for name in self.eval_evaders:
            check_training_evader(name, "eval_evaders")
        if self.discount < 1 and self.returns != "reward_to_go":
            raise ValueError("discount < 1 needs returns = 'reward_to_go' (an episode return is not discounted)")
        if self.minibatches > self.group_size * self.groups:
            raise ValueError(f"minibatches ({self.minibatches}) must not exceed the environments per update "
                             f"(group_size × groups = {self.group_size * self.groups})")
        if self.group_size < 2 and self.advantage == "env":
            raise ValueError("advantage 'env' normalises over the group: group_size must be >= 2")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


PRESETS = {
    # The paper's Algorithm and Implementation Details: G = 10, E = 600, T = 25, ε = 0.2, lr 1e-3
    # (it gives no K for MAGRPO; K = 4 keeps the run within 10 minutes on 2 cores).
    "paper": dict(group_size=10, groups=1, updates=600, horizon=25, epochs=4),
    # Tuned (docs/results.md): a behaviour-cloning warm start from the privileged look-ahead planner
    # (not in the paper), then MAGRPO with the evaluation's 60-step horizon, four groups (initial
    # states) per update, a lower learning rate and less exploration noise, as befits fine-tuning,
    # and the capture reward credited to the whole team (the blocker's part in a pincer counts).
    "default": dict(group_size=10, groups=4, updates=100, horizon=60, epochs=4, lr=3e-4, noise_start=0.3,
                    capture_credit="team", eval_every=10, bc_rounds=6, bc_teacher="planner", bc_updates=200,
                    bc_batch=16, bc_envs=384),
    # From scratch (no imitation, no planner, no critic; docs/results.md "From scratch" measures each
    # deviation from `paper`): the evaluation's 60-step horizon (captures happen in training), the
    # boundary term off (its spread swamped pursuit's), captures credited to the team, eight groups
    # per update, per-step rewards-to-go, and the egocentric observation layout "ego-v2"
    # (sim/observation.py); trained against the flee, learned, learned, flee, learned and random
    # evaders (33 / 50 / 17 %), mixed in every update (its groups take them in turn); PPO in 4
    # minibatches per epoch at CleanRL's lr 3e-4; the exploration noise annealed 0.5 → 0.15, not to
    # 0 (below ~0.15 the learned σ has collapsed and the KL of an update blows up); best.pt chosen
    # every 25 updates on 500 trials per evader. Four additions against the learned evader's orbit
    # (none in the paper): an encirclement term, each group started from the hardest of 4 candidate
    # states, the distance term measured to the evader's point 2 s ahead, and the reward-to-go
    # discounted by γ = 0.95 per step (a sooner capture counts for more). 1100 updates of 2 PPO epochs
    # each (fresh episodes rather than 4 epochs on fewer) with the lr annealed linearly to 0 (as
    # CleanRL's PPO): 23.5–24.7 min CPU on one core (measured per seed, docs/results.md).
    "scratch": dict(group_size=10, groups=8, updates=1100, anneal_lr=True, horizon=60, epochs=2,
                    minibatches=4, lr=3e-4, capture_credit="team", boundary_weight=0.0, returns="reward_to_go",
                    noise_end=0.15, encirclement_weight=0.35, start_screen=4, distance_lead=2.0, discount=0.95,
                    evader="heuristic+learned+learned+heuristic+learned+random", evader_turns="group",
                    eval_evaders=["heuristic", "random", "learned"], eval_every=25, eval_episodes=500,
                    policy=dict(observation="ego-v2")),
    # The robust pursuer's rounds (models/population.py, docs/results.md): the `scratch` recipe continued
    # from a trained policy (init_policy, set per round) against a population of evaders (evader, set per
    # round), over every team size 2–6 (half the updates at 2, where the targets are strictest), with a
    # lower start of the exploration noise and lr, as befits fine-tuning. The shipped pursuer's last phase
    # sets team_sizes=[2]: from a policy that has met every team size, more phases across them cost the
    # 2-pursuer cells (docs/results.md, "Why the last phase trains 2 pursuers").
    "robust": dict(group_size=10, groups=8, updates=300, anneal_lr=True, horizon=60, epochs=2, minibatches=4,
                   lr=2e-4, capture_credit="team", boundary_weight=0.0, returns="reward_to_go", noise_start=0.3,
                   noise_end=0.15, encirclement_weight=0.35, start_screen=4, distance_lead=2.0, discount=0.95,
                   evader="heuristic+learned+random", evader_turns="group", team_sizes=[2, 3, 2, 4, 2, 5, 2, 6],
                   eval_evaders=["heuristic", "random", "learned"], eval_every=0, eval_episodes=200,
                   policy=dict(observation="ego-v2")),
    # For tests: a second or two (no curves.png).
    "tiny": dict(group_size=4, groups=1, updates=3, horizon=8, epochs=2, eval_every=0, eval_episodes=4,
                 eval_horizon=8, checkpoint_every=2, plot=False, bc_envs=8, bc_updates=5, bc_batch=4, policy=dict(window=4)),
}


def make_config(preset: str = "default", file: str | Path | None = None, overrides: list[str] = ()) -> TrainConfig:
    """Preset ← config file (JSON or TOML) ← `key=value` overrides (dotted keys for policy.*)."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose from {sorted(PRESETS)}")
    layers = [PRESETS[preset]]
    if file is not None:
        path = Path(file)
        if not path.is_file():
            raise FileNotFoundError(f"config file {str(path)!r} does not exist")
        text = path.read_text()
        try:
            if path.suffix == ".toml":
                import tomllib
                layers.append(tomllib.loads(text))
            else:
                layers.append(json.loads(text))
        except ValueError as err:
            raise ValueError(f"config file {str(path)!r} is not valid {path.suffix.lstrip('.') or 'JSON'}: {err}")
    layers.append(fields.overrides(overrides, TrainConfig, "training config"))
    return fields.from_table(TrainConfig, functools.reduce(fields.merge, layers, {}), "training config")


def training_evaders(cfg: TrainConfig) -> list[str]:
    """The evaders the training episodes take in turn."""
    return ["heuristic", "random"] if cfg.evader == "mixed" else cfg.evader.split("+")


def group_evaders(cfg: TrainConfig, update: int) -> list[str]:
    """The evader of each group of this update (evader_turns)."""
    evaders, groups = training_evaders(cfg), update_plan(cfg, update)[1]
    if cfg.evader_turns == "update":
        return [evaders[update % len(evaders)]] * groups
    return [evaders[(update * cfg.groups + k) % len(evaders)] for k in range(groups)]


def evader_policy(names: list[str], group_size: int):
    """One evader policy for groups of group_size environments played by the evaders `names`."""
    kinds = list(dict.fromkeys(names))
    if len(kinds) == 1:
        return make_evader(kinds[0])
    return EvaderMix([make_evader(k) for k in kinds], np.repeat([kinds.index(n) for n in names], group_size))


def update_plan(cfg: TrainConfig, update: int) -> tuple[int, int, str]:
    """(N, groups, start layout) of this update (team_sizes, start)."""
    sizes = cfg.team_sizes or [cfg.n_pursuers]
    n = sizes[update % len(sizes)]
    return n, max(1, round(cfg.groups * cfg.n_pursuers / n)), cfg.start[(update // len(sizes)) % len(cfg.start)]


def world_config(cfg: TrainConfig, n_pursuers: int | None = None, start: str | None = None) -> WorldConfig:
    return WorldConfig(n_pursuers=n_pursuers or cfg.n_pursuers, horizon=cfg.horizon, capture_credit=cfg.capture_credit,
                       boundary_weight=cfg.boundary_weight, distance_reward=cfg.distance_reward,
                       encirclement_weight=cfg.encirclement_weight, distance_lead=cfg.distance_lead,
                       observation=cfg.policy.observation, start=start or cfg.start[0], contact=cfg.contact,
                       tracker=MOCK_HIL.scaled(cfg.tracker_noise) if cfg.tracker_noise else None)


# ---- warm start: behaviour cloning of a heuristic or the planner (not in the paper) -------
@torch.no_grad()
def bc_collect(team: TeamPolicy, cfg: TrainConfig, round_: int) -> dict:
    """One DAgger round: bc_envs episodes (half per evader) labelled with the teacher's actions a*."""
    wcfg = world_config(cfg)
    evaders = training_evaders(cfg)
    sizes = np.diff(np.linspace(0, cfg.bc_envs, len(evaders) + 1).astype(int))
    rng = torch.Generator().manual_seed(cfg.seed * 1_000 + round_)
    rollout_teacher = cfg.bc_teacher == ROLLOUT_TEACHER
    parts = []
    for k, (evader, b) in enumerate(zip(evaders, sizes)):
        world = PoolWorld(wcfg, int(b), make_evader(evader))
        teacher = LookaheadPlanner(wcfg, evader) if rollout_teacher else make_pursuer(cfg.bc_teacher, wcfg, evader)
        student = LearnedPursuer(team)  # the policy being trained (μ), followed on the real observations
        seeds = np.random.SeedSequence([cfg.seed, 77_777, round_, k]).generate_state(max(b, cfg.bc_screen),
                                                                                     dtype=np.uint64)
        if cfg.bc_screen:  # the starts the policy fails from first, then the others, each in seed order
            seeds = seeds[np.argsort(policy_captures(team, evader, wcfg, seeds), kind="stable")]
        obs = world.reset(seeds[:b])
        student.reset(int(b))
        all_obs, targets, active = [], [], []
        for _ in range(cfg.horizon):
            obs_t = torch.as_tensor(obs, dtype=torch.float32)
            # the rollout teacher continues with the student, in its state before this observation
            target = torch.as_tensor(teacher.plan(world, continuation=student) if rollout_teacher
                                     else pursuer_actions(teacher, obs, world), dtype=torch.float32)
            mu = torch.as_tensor(student.act(obs, live=~world.done), dtype=torch.float32)
            behave = target if round_ == 0 else mu  # round 0: the teacher drives; then the policy (DAgger)
            all_obs.append(obs_t)
            targets.append(target)
            active.append(torch.as_tensor(~world.done))
            obs = world.step((behave + cfg.bc_noise * torch.randn(behave.shape, generator=rng)).double().numpy()).obs
        parts.append(dict(obs=torch.stack(all_obs, 2), target=torch.stack(targets, 2),
                          mask=torch.stack(active, 1)[:, None, :].expand(int(b), cfg.n_pursuers, cfg.horizon).float()))
    return {key: torch.cat([p[key] for p in parts]) for key in parts[0]}


def bc_fit(team: TeamPolicy, optimizer, data: dict, cfg: TrainConfig, generator: torch.Generator) -> dict:
    """bc_updates Adam steps on minibatches of environments: MSE(μ, a*) + Gaussian NLL of a* for σ."""
    b = data["obs"].shape[0]
    for _ in range(cfg.bc_updates):
        idx = torch.randint(b, (min(cfg.bc_batch, b),), generator=generator)
        obs, target, mask = data["obs"][idx], data["target"][idx], data["mask"][idx]
        mu, sigma = team(obs, active=mask > 0)
        count = mask.sum()
        mse = ((mu - target).square().sum(-1) * mask).sum() / count
        nll = -(torch.distributions.Normal(mu.detach(), sigma).log_prob(target).sum(-1) * mask).sum() / count
        optimizer.zero_grad()
        (mse + 0.1 * nll).backward()  # the NLL only shapes σ (μ detached); 0.1 keeps its scale below the MSE's
        torch.nn.utils.clip_grad_norm_(team.parameters(), 1.0, foreach=True)
        optimizer.step()
    with torch.no_grad():  # the fit on (a sample of) the pooled data after this round
        idx = torch.arange(0, b, max(1, b // 256))
        mu, sigma = team(data["obs"][idx])
        mask = data["mask"][idx]
        mse = ((mu - data["target"][idx]).square().sum(-1) * mask).sum() / mask.sum()
        sig = (sigma.mean(-1) * mask).sum() / mask.sum()
    return dict(imitation_mse=mse.item(), sigma=sig.item())


def provenance(cfg: TrainConfig) -> dict:
    """What a run writes next to its results and into every policy file: its config, code version and the
    sha256 of every learned evader's graph it trains or is evaluated against."""
    import hashlib

    graphs = {name: learned_evader_graph(name) for name in {*training_evaders(cfg), *cfg.eval_evaders}
              if learned_evader_graph(name) is not None}
    return {"config": cfg.to_dict(), "code_version": code_version(),
            "evader_graphs": {name: hashlib.sha256(path.read_bytes()).hexdigest() for name, path in graphs.items()}}


def behaviour_cloning(team: TeamPolicy, cfg: TrainConfig, out: Path) -> None:
    """The warm start: bc_rounds DAgger rounds, logged to out/bc_log.csv; the result is saved as out/bc.pt."""
    optimizer = torch.optim.Adam(team.parameters(), lr=cfg.bc_lr, foreach=True)
    generator = torch.Generator().manual_seed(cfg.seed)
    t0, pooled = time.perf_counter(), None
    with (out / "bc_log.csv").open("w", newline="") as f:
        log = csv.writer(f)
        log.writerow(BC_LOG_FIELDS)
        for round_ in range(cfg.bc_rounds):
            team.eval()
            data = bc_collect(team, cfg, round_)
            pooled = data if pooled is None else {k: torch.cat([pooled[k], data[k]]) for k in data}
            team.train()
            stats = bc_fit(team, optimizer, pooled, cfg, generator)
            team.eval()
            evals = evaluate_policy(team, ["heuristic", "random"], cfg.n_pursuers, cfg.eval_episodes,
                                    cfg.eval_horizon, seed=20_000 + round_)
            log.writerow([round_ + 1, int(pooled["mask"].sum().item()), stats["imitation_mse"], stats["sigma"],
                          evals["heuristic"], evals["random"], time.perf_counter() - t0])
            f.flush()
    save_policy(team, out / "bc.pt", bc_rounds=cfg.bc_rounds, **provenance(cfg))


def group_advantages(returns: np.ndarray, cfg: TrainConfig) -> tuple[np.ndarray, float]:
    """Eq. 5 on returns (groups, G, N[, T]) → advantages of the same shape, fraction of zero-std groups."""
    axis = 1 if cfg.advantage == "env" else 2  # over the G environments per agent, or over the N agents
    mean = returns.mean(axis=axis, keepdims=True)
    std = returns.std(axis=axis, keepdims=True)
    return (returns - mean) / (std + cfg.tau), float((std < 1e-8).mean())


def variance_shares(term_returns: dict[str, np.ndarray], total: np.ndarray) -> dict[str, float]:
    """Each reward term's share of the within-group variance of the return, summing to one.

    term_returns[k] and total: (groups, G, N), total = Σ_k term_returns[k]. Share_k =
    Σ Cov_G(R_k, R) / Σ Var_G(R), summed over groups and agents: what part of the spread
    that GRPO ranks (Eq. 5) each term makes. NaN when the returns do not vary.
    """
    centred = total - total.mean(axis=1, keepdims=True)
    var = float((centred * centred).sum())
    return {k: float(((r - r.mean(axis=1, keepdims=True)) * centred).sum()) / var if var > 0 else float("nan")
            for k, r in term_returns.items()}


def ar1_noise(previous: torch.Tensor | None, rho: float, like: torch.Tensor) -> torch.Tensor:
    """ξ_t = ρ ξ_{t−1} + √(1 − ρ²) ε_t, ξ_0 = ε_0: unit variance at every step, correlation ρ^k at lag k."""
    fresh = torch.randn_like(like)
    return fresh if previous is None else rho * previous + (1 - rho**2) ** 0.5 * fresh


def reward_to_go(rewards: np.ndarray, discount: float) -> np.ndarray:
    """Σ_{t' ≥ t} γ^(t'−t) r_t' along the last axis, as R_t = r_t + γ R_{t+1}."""
    returns = rewards.copy()
    for t in range(rewards.shape[-1] - 2, -1, -1):
        returns[..., t] += discount * returns[..., t + 1]
    return returns


@torch.no_grad()
def hard_starts(team: TeamPolicy, cfg: TrainConfig, update: int, evaders: list[str]):
    """One initial state per group: of `start_screen` candidates, the one the current μ does worst from
    against the group's evader — not caught (farthest nearest pursuer at the end first), else caught latest."""
    (n, groups, start), k = update_plan(cfg, update), cfg.start_screen
    wcfg = world_config(cfg, n, start)
    world = PoolWorld(wcfg, groups * k, evader_policy(evaders, k))
    seeds = np.random.SeedSequence([cfg.seed, update, 1]).generate_state(groups * k, dtype=np.uint64)
    rollout(LearnedPursuer(team), world, seeds)  # from the candidates world.sample_initial_state(seeds)
    gap = np.linalg.norm(world.state.pos[:, :-1] - world.state.pos[:, -1:], axis=-1).min(axis=1)
    hardness = np.where(world.captured, world.t, wcfg.horizon + gap).reshape(groups, k)
    return world.sample_initial_state(seeds[np.arange(groups) * k + hardness.argmax(axis=1)])


@torch.no_grad()
def collect(team: TeamPolicy, cfg: TrainConfig, update: int, noise_std: float):
    """Algorithm 1, lines 2–8: G environments per group from one initial state, T steps.

    Returns the batch, the returns the advantage is computed from — (groups, G, N) mean episode
    returns R̄ = Σ_t r_t / T, or (groups, G, N, T) rewards-to-go / T — and the diagnostics.
    """
    evaders = group_evaders(cfg, update)
    (n, groups, start), g, t_max = update_plan(cfg, update), cfg.group_size, cfg.horizon
    b = g * groups
    world = PoolWorld(world_config(cfg, n, start), b, evader_policy(evaders, g))
    seeds = np.random.SeedSequence([cfg.seed, update]).generate_state(b + groups, dtype=np.uint64)
    # one initial state per group
    starts = hard_starts(team, cfg, update, evaders) if cfg.start_screen else world.sample_initial_state(seeds[b:])
    obs = world.reset(seeds[:b], state=starts.take(np.repeat(np.arange(groups), g)))
    episodes = Episodes(team, b, n)  # steps the environments still playing
    alpha = cfg.policy.alpha
    all_obs, actions, logps, active = [], [], [], []
    rewards = np.zeros((b, n, t_max))
    term_returns = {k: np.zeros((b, n)) for k in REWARD_TERMS}
    speed_sum, speed_count = 0.0, 0
    xi = None  # the correlated part of the exploration noise (noise_correlation), (B, N, 2)
    for t in range(t_max):
        obs_t = torch.as_tensor(obs, dtype=torch.float32)
        live = ~world.done
        envs, mu, sigma = episodes.step(obs_t, live)
        dist = gaussian(mu, sigma, noise_std)
        if cfg.noise_correlation:  # a = μ + σ ε + ν ξ_t
            rows = torch.as_tensor(envs)
            xi = torch.zeros(b, n, 2) if t == 0 else xi
            xi[rows] = ar1_noise(None if t == 0 else xi[rows], cfg.noise_correlation, mu)
            sampled = mu + sigma * torch.randn_like(mu) + noise_std * xi[rows]
        else:
            sampled = dist.sample()
        if cfg.action_logp == "applied":
            sampled = sampled.clamp(-alpha, alpha)  # what the world applies
        action = torch.zeros(b, n, 2)  # a finished environment's action is ignored by the world
        action[envs] = sampled
        logp = torch.zeros(b, n)
        logp[envs] = dist.log_prob(sampled).sum(-1)  # log π_θold(a | o, h): the step path equals the parallel pass
        all_obs.append(obs_t)
        actions.append(action)
        logps.append(logp)
        active.append(torch.as_tensor(live))
        result = world.step(action.double().numpy())
        rewards[..., t] = result.reward
        for k in REWARD_TERMS:
            term_returns[k] += result.terms[k]
        speed_sum += float(world.state.speed[live, :n].sum())
        speed_count += int(live.sum()) * n
        obs = result.obs
    if cfg.returns == "episode":
        returns = rewards.sum(-1) / t_max  # R̄_g^i = R_g^i / T
    else:
        returns = reward_to_go(rewards, cfg.discount) / t_max  # Σ_{t' ≥ t} γ^(t'−t) r_t' / T
    batch = dict(obs=torch.stack(all_obs, 2), actions=torch.stack(actions, 2), old_logp=torch.stack(logps, 2),
                 mask=torch.stack(active, 1)[:, None, :].expand(b, n, t_max).float())
    shares = variance_shares({k: v.reshape(groups, g, n) for k, v in term_returns.items()},
                             rewards.sum(-1).reshape(groups, g, n))
    diagnostics = dict(success_rate=float(world.captured.mean()), mean_speed=speed_sum / max(speed_count, 1),
                       **{f"var_share_{k}": v for k, v in shares.items()})
    label = evaders[0] if len(set(evaders)) == 1 else "+".join(evaders)
    return batch, returns.reshape(groups, g, *returns.shape[1:]), diagnostics, label


def ppo_update(team, optimizer, batch, advantages: torch.Tensor, cfg: TrainConfig, noise_std: float) -> dict:
    """Algorithm 1, lines 13–19: K epochs of PPO-clip against the frozen old policy (Eq. 6), each epoch
    in `minibatches` gradient steps over a random partition of the environments (whole trajectories)."""
    adv = advantages[..., None] if advantages.ndim == 2 else advantages  # (B, N): shared by a trajectory's steps
    b = batch["obs"].shape[0]
    stats = {}
    for _ in range(cfg.epochs):
        # one minibatch: the whole batch, in order (no random draw, so K full-batch epochs stay as they were)
        for envs in [slice(None)] if cfg.minibatches == 1 else torch.randperm(b).tensor_split(cfg.minibatches):
            obs, actions, old_logp, mask = (batch[k][envs] for k in ("obs", "actions", "old_logp", "mask"))
            count = mask.sum()
            dist = gaussian(*team(obs, active=mask > 0), noise_std)  # the steps the loss counts
            logp = dist.log_prob(actions).sum(-1)
            log_ratio = logp - old_logp
            ratio = log_ratio.exp()  # ρ_{g,t}^i
            surrogate = torch.min(ratio * adv[envs], ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * adv[envs])
            loss = -(surrogate * mask).sum() / count
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(team.parameters(), cfg.max_grad_norm, foreach=True)
            optimizer.step()
        with torch.no_grad():  # the last minibatch of the last epoch
            stats = dict(objective=-loss.item(),
                         approx_kl=(((ratio - 1) - log_ratio) * mask).sum().item() / count.item(),
                         clip_fraction=(((ratio - 1).abs() > cfg.clip).float() * mask).sum().item() / count.item(),
                         entropy=(dist.entropy().sum(-1) * mask).sum().item() / count.item())
    return stats


def policy_captures(team: TeamPolicy, evader: str, wcfg: WorldConfig, seeds: np.ndarray) -> np.ndarray:
    """Whether the policy's μ captures `evader` in the episode of each seed → (B,) bool."""
    world = PoolWorld(wcfg, len(seeds), make_evader(evader))
    rollout(LearnedPursuer(team), world, seeds)
    return world.captured.copy()


def evaluate_policy(team: TeamPolicy, evaders: list[str], n_pursuers: int, episodes: int, horizon: int,
                    seed: int = 0) -> dict[str, float]:
    """Deterministic (μ) trials on seeds disjoint from training's, in the default world (the paper's
    rewards do not matter here, only captures), every evader on the same `episodes` seeds, all in one
    batch → the success rate against each evader."""
    wcfg = WorldConfig(n_pursuers=n_pursuers, horizon=horizon, observation=team.config.observation)
    world = PoolWorld(wcfg, episodes * len(evaders), evader_policy(evaders, episodes))
    rollout(LearnedPursuer(team), world, np.tile(episode_seeds(seed, episodes), len(evaders)))
    return {name: float(caught.mean()) for name, caught in zip(evaders, world.captured.reshape(len(evaders), -1))}


def plot_log(csv_path: Path, png_path: Path) -> None:
    """The learning curves and the diagnostics of log.csv in one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(csv_path.open()))
    if not rows:
        return
    x = [int(r["update"]) for r in rows]

    def series(key):
        return [float(r[key]) if r.get(key) not in ("", None) else float("nan") for r in rows]

    panels = [("mean_return", "mean return R̄"), ("success_rate", "training episodes that capture"),
              ("mean_speed", "mean pursuer speed (m/s)"), ("approx_kl", "approx KL"),
              ("clip_fraction", "clip fraction"), ("entropy", "entropy"), ("steps_per_s", "env steps / s")]
    fig, axes = plt.subplots(3, 3, figsize=(14, 10))
    for ax, (key, title) in zip(axes.flat, panels):
        ax.plot(x, series(key), lw=0.8)
        ax.set_title(title, fontsize=9)
    ax = axes.flat[7]
    window = max(1, min(25, len(rows) // 10))
    for term in REWARD_TERMS:  # a running mean: single updates swing between 0 and 1
        shares = np.convolve(np.nan_to_num(series(f"var_share_{term}")), np.ones(window) / window, mode="valid")
        ax.plot(x[window - 1:], shares, lw=0.8, label=term)
    ax.set_title(f"share of within-group return variance ({window}-update mean)", fontsize=9)
    ax.legend(fontsize=7)
    ax = axes.flat[8]
    for key in (k for k in rows[0] if k.startswith("eval_")):
        pts = [(int(r["update"]), float(r[key])) for r in rows if r[key] != ""]
        if pts:
            ax.plot(*zip(*pts), "o-", ms=3, label=key.removeprefix("eval_"))
    ax.set_title("eval success (deterministic μ)", fontsize=9)
    ax.legend(fontsize=7)
    for ax in axes.flat:
        ax.set_xlabel("update", fontsize=8)
    fig.tight_layout()
    fig.savefig(png_path, dpi=100)
    plt.close(fig)


def train(cfg: TrainConfig, out: str | Path, resume: bool = True, progress: bool = True,
          stop_after: int | None = None) -> dict:
    """Train into `out` (config.json, log.csv, curves.png, checkpoint.pt, policy.pt, best.pt; with the
    warm start also bc_log.csv and bc.pt).

    Resumes from out/checkpoint.pt when there is one (same config required); `stop_after`
    ends this call after that many updates (checkpointed), as an interruption would.
    """
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    team = TeamPolicy(cfg.policy, cfg.shared, cfg.n_pursuers)
    optimizer = torch.optim.Adam(team.parameters(), lr=cfg.lr, foreach=True)
    # θ̄ (policy_average): what is evaluated and saved; None = θ itself
    average = (torch.optim.swa_utils.AveragedModel(team, multi_avg_fn=torch.optim.swa_utils.get_ema_multi_avg_fn(
        cfg.policy_average)) if cfg.policy_average else None)
    start, best = 0, -1.0
    ckpt_path, log_path = out / CHECKPOINT, out / "log.csv"

    cpu_before = 0.0  # CPU seconds of earlier calls (resumed runs)

    def cpu_s() -> float:
        return cpu_before + time.process_time() - cpu0

    def checkpoint(update: int) -> None:
        torch.save(dict(config=cfg.to_dict(), team=team.state_dict(), optimizer=optimizer.state_dict(),
                        average=average.state_dict() if average else None,
                        torch_rng=torch.get_rng_state(), update=update, best=best, cpu_s=cpu_s()), ckpt_path)

    resumed = resume and ckpt_path.exists()
    if resumed:
        try:
            ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        except Exception as err:  # truncated or not a torch file
            raise ValueError(f"checkpoint {str(ckpt_path)!r} is corrupt: {type(err).__name__}: {err}")
        try:
            # a field added since the checkpoint was written reads as its default
            if TrainConfig(**ckpt["config"]).to_dict() != cfg.to_dict():
                raise ValueError(f"checkpoint {str(ckpt_path)!r} was trained with another config; "
                                 f"use a new --out or the same config")
            team.load_state_dict(ckpt["team"])
            optimizer.load_state_dict(ckpt["optimizer"])
            if average:
                average.load_state_dict(ckpt["average"])
            torch.set_rng_state(ckpt["torch_rng"])
            start, best, cpu_before = ckpt["update"], ckpt["best"], ckpt.get("cpu_s", 0.0)
        except (KeyError, TypeError, RuntimeError) as err:
            raise ValueError(f"checkpoint {str(ckpt_path)!r} is corrupt: {type(err).__name__}: {err}")
    prov = provenance(cfg)
    (out / "config.json").write_text(json.dumps(prov, indent=2) + "\n")
    t0, cpu0 = time.perf_counter(), time.process_time()  # wall and CPU times below include the warm start
    if cfg.init_policy and not resumed:
        start_from = load_policy(cfg.init_policy)
        try:
            if dataclasses.asdict(start_from.config) != dataclasses.asdict(cfg.policy):
                raise RuntimeError(f"its policy config is {dataclasses.asdict(start_from.config)}")
            team.load_state_dict(start_from.state_dict())
        except RuntimeError as err:
            raise ValueError(f"init_policy {cfg.init_policy!r} does not fit this config's policy: {err}")
    if cfg.bc_rounds and not resumed:  # the warm start (a checkpoint is only written after it)
        behaviour_cloning(team, cfg, out)
        checkpoint(0)
    fields = log_fields(cfg)
    if start == 0 or not log_path.exists():
        with log_path.open("w", newline="") as f:
            csv.writer(f).writerow(fields)
    else:  # drop the rows logged after the checkpoint: those updates run again
        with log_path.open(newline="") as f:
            kept = list(csv.reader(f))[1:]
        with log_path.open("w", newline="") as f:
            csv.writer(f).writerows([fields] + [r for r in kept if len(r) == len(fields) and int(r[0]) <= start])
    bar = tqdm(range(start, cfg.updates), initial=start, total=cfg.updates, disable=not progress, desc="MAGRPO")
    for update in bar:
        if stop_after is not None and update - start >= stop_after:
            checkpoint(update)
            return dict(updates=update, wall_s=time.perf_counter() - t0)
        tick = time.perf_counter()
        frac = update / max(cfg.updates - 1, 1)
        noise_std = cfg.noise_start + frac * (cfg.noise_end - cfg.noise_start)  # linear annealing
        if cfg.anneal_lr:
            for group in optimizer.param_groups:
                group["lr"] = cfg.lr * (1.0 - update / cfg.updates)
        team.eval()
        batch, returns, diagnostics, evader = collect(team, cfg, update, noise_std)
        advantages, zero_std = group_advantages(returns, cfg)
        adv = torch.as_tensor(advantages.reshape(-1, *advantages.shape[2:]), dtype=torch.float32)
        team.train()
        stats = ppo_update(team, optimizer, batch, adv, cfg, noise_std)
        if average:
            average.update_parameters(team)  # θ̄ ← β θ̄ + (1 − β) θ (θ̄ = θ after the first update)
        evaluated = average.module if average else team
        mean_return = float(returns.mean() if cfg.returns == "episode" else returns[..., 0].mean())
        row = dict(update=update + 1, evader=evader, mean_return=mean_return, zero_std_fraction=zero_std,
                   noise_std=noise_std, **diagnostics, **stats, **{f"eval_{name}": "" for name in cfg.eval_evaders})
        last = update + 1 == cfg.updates
        if last or (cfg.eval_every and (update + 1) % cfg.eval_every == 0):
            evaluated.eval()
            rates = evaluate_policy(evaluated, list(cfg.eval_evaders), cfg.n_pursuers, cfg.eval_episodes,
                                    cfg.eval_horizon, seed=10_000 + update)
            row.update({f"eval_{name}": rate for name, rate in rates.items()})
            score = sum(row[f"eval_{name}"] for name in cfg.eval_evaders)
            if score > best:
                best = score
                save_policy(evaluated, out / "best.pt", update=update + 1,
                            **{f"eval_{name}": row[f"eval_{name}"] for name in cfg.eval_evaders}, **prov)
        elapsed = time.perf_counter() - tick
        row.update(wall_s=time.perf_counter() - t0, cpu_s=cpu_s(),
                   steps_per_s=batch["obs"].shape[0] * cfg.horizon / elapsed)
        with log_path.open("a", newline="") as f:
            csv.writer(f).writerow([row[k] for k in fields])
        bar.set_postfix(ret=f"{row['mean_return']:.2f}", succ=f"{diagnostics['success_rate']:.2f}",
                        kl=f"{stats['approx_kl']:.4f}")
        if last or (cfg.checkpoint_every and (update + 1) % cfg.checkpoint_every == 0):
            checkpoint(update + 1)
    save_policy(average.module if average else team, out / "policy.pt", updates=cfg.updates, **prov)
    if cfg.plot:
        plot_log(log_path, out / "curves.png")
    return dict(updates=cfg.updates, wall_s=time.perf_counter() - t0)

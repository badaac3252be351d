"""Seeded evaluation of pursuers against evaders (`shark-policy eval`).

Trials start from seeded initial states in the world's start layout (every pursuer at least
1 m from the evader); the report is the success rate with its 95 % Wilson interval, the mean
steps (and seconds) to capture over the successful trials, the start layout, the tracker
degradation the pursuers observed through and, with contact on, how often robots touched.
All trials run as one batch.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..sim.evaders import make_evader
from ..sim.planner import LookaheadPlanner, RolloutPlanner
from ..sim.pursuers import Intercept, PurePursuit
from ..sim.world import PoolWorld, WorldConfig

HEURISTIC_PURSUERS = {"pure_pursuit": PurePursuit, "intercept": Intercept}


def wilson_interval(successes: int, trials: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion."""
    if trials <= 0:
        raise ValueError("wilson_interval needs at least one trial")
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def episode_seeds(seed: int, episodes: int) -> np.ndarray:
    """Independent per-trial seeds derived from one run seed."""
    return np.random.SeedSequence(seed).generate_state(episodes, dtype=np.uint64)


def make_pursuer(spec: str, config: WorldConfig, evader: str = "heuristic"):
    """A pursuer policy from a heuristic name, "planner" (privileged: it models `evader`,
    sim/planner.py), "planner:FILE" (the planner continuing with that policy) or a policy file."""
    if spec == LookaheadPlanner.name:
        return LookaheadPlanner(config, evader)
    if spec.startswith(LookaheadPlanner.name + ":"):
        policy = make_pursuer(spec.partition(":")[2], config, evader)
        if not hasattr(policy, "fork"):
            raise ValueError(f"pursuer {spec!r}: the planner can only continue with a .pt policy file")
        return RolloutPlanner(LookaheadPlanner(config, evader), policy)
    if spec in HEURISTIC_PURSUERS:
        cls = HEURISTIC_PURSUERS[spec]
        return cls(pursuer_speed=config.pursuer_profile.max_speed) if cls is Intercept else cls()
    path = Path(spec)
    if not path.exists():
        raise FileNotFoundError(f"pursuer {spec!r} is neither a heuristic ({', '.join(HEURISTIC_PURSUERS)}), "
                                f"{LookaheadPlanner.name!r} nor an existing policy file")
    if path.suffix == ".pt":  # a trained policy or training checkpoint; torch only on this path
        try:
            from .policy import LearnedPursuer, load_policy
        except ImportError as err:
            raise ValueError(f"pursuer file {spec!r} needs torch (pip install 'sharkswarm[train]'): {err}")
        team = load_policy(path)
        if not team.shared and team.n_pursuers != config.n_pursuers:
            raise ValueError(f"pursuer file {spec!r} has one network per pursuer for {team.n_pursuers} "
                             f"pursuers; the world has {config.n_pursuers}")
        return LearnedPursuer(team, name=path.stem)
    if path.suffix == ".onnx":  # an exported step graph: onnxruntime only, as on the pool computer
        from .onnx_policy import OnnxPursuer

        pursuer = OnnxPursuer(path)
        if config.n_pursuers not in pursuer.policy.card.team_sizes:
            raise ValueError(f"pursuer file {spec!r} supports team sizes {pursuer.policy.card.team_sizes}, "
                             f"not {config.n_pursuers}")
        return pursuer
    raise ValueError(f"pursuer file {spec!r}: no loader for {path.suffix or 'this'} files (.pt or .onnx)")


@dataclass
class EvalResult:
    pursuer: str
    evader: str
    pursuers: int
    episodes: int
    seed: int
    successes: int
    success_rate: float
    ci_low: float
    ci_high: float
    mean_steps_to_capture: float | None
    mean_seconds_to_capture: float | None
    horizon_steps: int
    dt: float
    start: str = "uniform"
    tracker_noise: dict | None = None  # the TrackerNoise fields; None: the true poses
    contact: bool = False
    mean_contacts: float | None = None  # per episode, with contact on: times two robots came into touch
    episodes_with_contact: int | None = None

    def summary(self) -> str:
        steps = ("n/a" if self.mean_steps_to_capture is None else
                 f"{self.mean_steps_to_capture:.1f} steps ({self.mean_seconds_to_capture:.1f} s)")
        world = [f"start {self.start}"] if self.start != "uniform" else []
        if self.tracker_noise is not None:
            world.append("tracker " + ", ".join(f"{k} {v:g}" for k, v in self.tracker_noise.items()))
        if self.contact:
            world.append(f"contacts {self.mean_contacts:.2f} per episode, in {self.episodes_with_contact} of {self.episodes}")
        return (f"{self.pursuer} ×{self.pursuers} vs {self.evader}: success {self.successes}/{self.episodes} "
                f"= {100 * self.success_rate:.1f} % (95 % CI {100 * self.ci_low:.1f}–{100 * self.ci_high:.1f} %), "
                f"mean time to capture {steps}" + "".join(f"; {w}" for w in world))


def pursuer_actions(pursuer, obs: np.ndarray, world: PoolWorld) -> np.ndarray:
    """Actions (B, N, 2): pursuers act on their observations (in the layout each reads), the privileged
    planners on the world."""
    if isinstance(pursuer, LookaheadPlanner):
        return pursuer.plan(world)
    if isinstance(pursuer, RolloutPlanner):
        return pursuer.plan(world, world.observe_for(pursuer.policy, obs))
    if getattr(pursuer, "steps_live_only", False):  # a learned pursuer: the finished episodes are not stepped
        return pursuer.act(world.observe_for(pursuer, obs), live=~world.done)
    return pursuer.act(world.observe_for(pursuer, obs))


def rollout(pursuer, world: PoolWorld, seeds: np.ndarray) -> np.ndarray:
    """Run one episode per seed to the end; returns positions (T+1, B, R, 2)."""
    obs = world.reset(seeds)
    if hasattr(pursuer, "reset"):
        pursuer.reset(world.batch_size)
    track = [world.state.pos.copy()]
    while not world.done.all():
        obs = world.step(pursuer_actions(pursuer, obs, world)).obs
        track.append(world.state.pos.copy())
    return np.stack(track)


@dataclass
class Trials:
    """What happened in each trial: positions (T+1, B, R, 2), captured (B,), steps played (B,), contacts (B,)."""

    positions: np.ndarray
    captured: np.ndarray
    steps: np.ndarray
    contacts: np.ndarray


def evaluate(pursuer_spec, evader_name: str, config: WorldConfig, episodes: int = 100,
             seed: int = 0) -> tuple[EvalResult, Trials]:
    """Evaluate a pursuer against an evader over seeded trials; `pursuer_spec` is what make_pursuer takes,
    or a pursuer object (`act(obs)`, optionally `reset(batch)` and `observation`, as sim/pursuers.py)."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if isinstance(pursuer_spec, str):
        pursuer = make_pursuer(pursuer_spec, config, evader_name)
    else:
        pursuer, pursuer_spec = pursuer_spec, getattr(pursuer_spec, "name", type(pursuer_spec).__name__)
    world = PoolWorld(config, batch_size=episodes, evader=make_evader(evader_name))
    positions = rollout(pursuer, world, episode_seeds(seed, episodes))
    captured = world.captured.copy()
    n_ok = int(captured.sum())
    low, high = wilson_interval(n_ok, episodes)
    steps = world.t[captured]
    result = EvalResult(
        pursuer=pursuer_spec, evader=evader_name, pursuers=config.n_pursuers, episodes=episodes, seed=seed,
        successes=n_ok, success_rate=n_ok / episodes, ci_low=low, ci_high=high,
        mean_steps_to_capture=float(steps.mean()) if n_ok else None,
        mean_seconds_to_capture=float(world.capture_time[captured].mean()) if n_ok else None,
        horizon_steps=config.horizon, dt=config.dt, start=config.start,
        tracker_noise=None if config.tracker is None else asdict(config.tracker), contact=config.contact,
        mean_contacts=float(world.contacts.mean()) if config.contact else None,
        episodes_with_contact=int((world.contacts > 0).sum()) if config.contact else None)
    return result, Trials(positions, captured, world.t.copy(), world.contacts.copy())


def write_json(result: EvalResult, path: str | Path) -> None:
    Path(path).write_text(json.dumps(asdict(result), indent=2) + "\n")


def plot_trajectories(trials: Trials, config: WorldConfig, path: str | Path, max_episodes: int = 4,
                      title: str = "") -> None:
    """Draw the first few trials' paths in the pool (pursuers solid, the evader dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = min(max_episodes, trials.positions.shape[1])
    fig, axes = plt.subplots(1, k, figsize=(3.6 * k, 3.8), squeeze=False)
    h = config.half_size
    n = config.n_pursuers
    for e, ax in enumerate(axes[0]):
        end = int(trials.steps[e]) + 1
        path_e = trials.positions[:end, e]
        captured = bool(trials.captured[e])
        ax.add_patch(plt.Rectangle((-h, -h), 2 * h, 2 * h, fill=False, lw=1.5, color="0.3"))
        for r in range(n + 1):
            colour = "tab:red" if r == n else f"C{r}"
            ax.plot(path_e[:, r, 0], path_e[:, r, 1], "--" if r == n else "-", color=colour, lw=1.2,
                    label="evader" if r == n else f"pursuer {r}")
            ax.plot(*path_e[0, r], "o", color=colour, ms=4)
            ax.plot(*path_e[-1, r], "x" if r == n else ">", color=colour, ms=6)
        if captured:
            ax.add_patch(plt.Circle(path_e[-1, n], config.capture_radius, fill=False, color="tab:red"))
        ax.set_title(f"trial {e}: {'captured' if captured else 'escaped'} after "
                     f"{(end - 1) * config.dt:.1f} s", fontsize=9)
        ax.set_xlim(-h - 0.1, h + 0.1)
        ax.set_ylim(-h - 0.1, h + 0.1)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    axes[0][0].legend(fontsize=7, loc="upper left")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

"""The batched pool pursuit–evasion world: N pursuers (2–6) chase one evader.

B environments step at once on numpy arrays. Robots are indexed pursuers first
(0 … N−1), the evader last (N). One control step holds the commands for dt seconds,
integrated in `substeps` sub-steps (sim/motion.py); capture (any pursuer within R_c
of the evader) is checked after every sub-step and ends that environment's episode
for the whole team. An episode also ends at the horizon.

Default timing: dt = 0.5 s, 10 sub-steps of 50 ms. A control period of 0.5 s is what
the robots' CPG can follow (a tail beat at 1–2 Hz needs a beat or so to change speed,
τ_v = 0.5 s); the 50 ms sub-step bounds the capture-detection error by the closing
speed × 50 ms ≤ 2.5 cm ≪ R_c = 0.3 m, and matches the overhead camera's frame period
within a factor of two. Horizon: 60 steps (30 s), the length of the paper's pool trial.

Start layouts (`WorldConfig.start`), drawn from the environment's seed: `uniform` (every
robot anywhere inside the margin, every pursuer at least min_start_distance from the evader),
`lineup` (the pursuers side by side along one wall, facing in; the evader in the far half),
`corners` (the pursuers in distinct corners facing the centre, beyond four at wall midpoints;
the evader anywhere at least min_start_distance away), `centre` (the evader at the centre, the
pursuers spread evenly in bearing around it on the margin's square, facing it).

Off by default: `tracker` degrades what the pursuers observe as the overhead tracker would
(sim/tracker_noise.py); `contact` makes the robots bodies that cannot pass through each other
(sim/motion.py `separate_bodies`); `contacts` counts, per episode, the times two robots came
into touch.

Randomness (initial states, process noise, the random evader, the tracker's noise) comes from
one stream per environment (sim/rng.py): a seed gives the same episode in any batch. `reset`
starts every environment's episode; `reset_envs` restarts some while the others go on (an
environment that finished, in a batched RL env), each as `reset` with its seed would start it.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from typing import Annotated, Literal

import numpy as np

from .. import fields
from ..fields import NonNegativeFloat, PositiveFloat, PositiveInt, Range, from_table

from .motion import (ACTION_BOUND, EVADER_PROFILE, PURSUER_PROFILE, MotionProfile, ProfileArrays,
                     action_to_command, command_targets, integrate_substep, lag_decay, separate_bodies, wrap_angle)
from .observation import DEFAULT_LAYOUT, Layout, pursuer_observations
from .reward import pursuer_rewards
from .rng import BatchRng
from .tracker_noise import TrackedPoses, TrackerNoise

MIN_PURSUERS, MAX_PURSUERS = 2, 6
TeamSize = Annotated[int, Range(ge=MIN_PURSUERS, le=MAX_PURSUERS)]  # pursuers in a team
StartLayout = Literal["uniform", "lineup", "corners", "centre"]
START_LAYOUTS = typing.get_args(StartLayout)


@dataclass(frozen=True)
class WorldConfig:
    """Everything that defines the game; SI units."""

    n_pursuers: TeamSize = 2
    half_size: PositiveFloat = 2.0  # m: walls at |x| = |y| = half_size
    dt: PositiveFloat = 0.5  # s: control period
    substeps: PositiveInt = 10
    horizon: PositiveInt = 60  # control steps per episode
    capture_radius: PositiveFloat = 0.3  # m, R_c
    capture_credit: Literal["capturer", "team"] = "capturer"  # r_cap to the pursuer(s) within R_c, or to all
    boundary_metric: Literal["chebyshev", "euclidean"] = "chebyshev"  # how |d_i| of r_safe is read (sim/reward.py)
    boundary_weight: NonNegativeFloat = 1.0  # scale of r_safe (the paper: 1; 0 switches the term off)
    distance_reward: Literal["own", "nearest"] = "own"  # r_aux from each pursuer's own distance (the paper) or the team's nearest
    encirclement_weight: NonNegativeFloat = 0.0  # w_enc of r_enc (sim/reward.py; not in the paper, 0 = off)
    distance_lead: NonNegativeFloat = 0.0  # s: r_aux measured to the evader's point this far ahead (not in the paper; 0 = off)
    min_start_distance: float = 1.0  # m: every pursuer starts at least this far from the evader
    start_margin: float = 0.3  # m: initial positions keep this far from the walls
    pursuer_profile: MotionProfile = field(default_factory=lambda: PURSUER_PROFILE)
    evader_profile: MotionProfile = field(default_factory=lambda: EVADER_PROFILE)
    process_noise: bool = False  # draw the profiles' speed/yaw noise
    observation: Layout = DEFAULT_LAYOUT  # the pursuers' observation layout (sim/observation.py)
    start: StartLayout = "uniform"  # the start layout (module docstring)
    tracker: TrackerNoise | None = None  # the pursuers observe through this tracker degradation; None: the true poses
    contact: bool = False  # robots are discs of their profile's body_width that cannot overlap

    def __post_init__(self) -> None:
        fields.check(self, "world config")
        room = 2.0 * (self.half_size - self.start_margin)
        if room <= 0 or self.min_start_distance >= room:
            raise ValueError(f"pool of half size {self.half_size} m with margin {self.start_margin} m cannot "
                             f"fit a start distance of {self.min_start_distance} m")

    @property
    def n_robots(self) -> int:
        return self.n_pursuers + 1

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "WorldConfig":
        return from_table(cls, data, "world config")


@dataclass
class WorldState:
    """Kinematic state of B environments; robots pursuers first, evader last."""

    pos: np.ndarray  # (B, R, 2) m
    heading: np.ndarray  # (B, R) rad
    speed: np.ndarray  # (B, R) m/s, forward
    yaw_rate: np.ndarray  # (B, R) rad/s
    vel: np.ndarray  # (B, R, 2) m/s, actual velocity over the last sub-step

    def copy(self) -> "WorldState":
        return WorldState(*(np.array(getattr(self, f.name)) for f in dataclasses.fields(self)))

    def take(self, index) -> "WorldState":
        """The environments at `index` (keeps the batch axis)."""
        index = np.atleast_1d(index)
        return WorldState(*(np.array(getattr(self, f.name)[index]) for f in dataclasses.fields(self)))


@dataclass
class StepResult:
    obs: np.ndarray  # (B, N, D) observations after the step
    reward: np.ndarray  # (B, N); 0 for environments already finished before the step
    terminated: np.ndarray  # (B,) captured during this step
    truncated: np.ndarray  # (B,) reached the horizon during this step
    done: np.ndarray  # (B,) finished (now or earlier)
    terms: dict  # reward terms, each (B, N)


class PoolWorld:
    """B pool pursuit–evasion environments stepped together.

    The evader is a policy object (sim/evaders.py) that the world asks for its action
    each step; pursuers' actions come from the caller.
    """

    def __init__(self, config: WorldConfig | None = None, batch_size: int = 1, evader=None):
        from .evaders import FleeEvader  # the default evader

        self.config = config or WorldConfig()
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.batch_size = batch_size
        self.evader = evader if evader is not None else FleeEvader()
        n = self.config.n_pursuers
        self.profiles = ProfileArrays.stack([self.config.pursuer_profile] * n + [self.config.evader_profile],
                                            batch_size)
        self.rng = BatchRng(np.arange(batch_size, dtype=np.uint64))
        self.state: WorldState | None = None
        self.t = np.zeros(batch_size, dtype=np.int64)  # control steps played
        self.elapsed = np.zeros(batch_size)  # s of simulated time since the episode start
        self.done = np.ones(batch_size, dtype=bool)
        self.captured = np.zeros(batch_size, dtype=bool)
        self.capture_time = np.full(batch_size, np.nan)  # s from the episode start
        self.contacts = np.zeros(batch_size, dtype=np.int64)  # times two robots came into touch (contact on)
        self.tracks: TrackedPoses | None = None  # what the pursuers observe, with a tracker degradation
        self._touching = None  # (B, pairs): which robots touch now

    # ---- episodes -------------------------------------------------------------------
    def sample_initial_state(self, seeds) -> WorldState:
        """Random initial states in the config's start layout, one per seed (same seed → same state)."""
        cfg = self.config
        seeds = np.atleast_1d(np.asarray(seeds, dtype=np.uint64))
        rng = BatchRng(seeds)
        r = cfg.n_robots
        lim = cfg.half_size - cfg.start_margin
        if cfg.start == "lineup":
            pos, heading = _lineup(rng, cfg.n_pursuers, lim)
        elif cfg.start == "centre":
            pos, heading = _around_the_centre(rng, cfg.n_pursuers, lim)
        else:
            heading = (rng.uniform(r) * 2.0 - 1.0) * np.pi
            pos = (rng.uniform(r, 2) * 2.0 - 1.0) * lim
            if cfg.start == "corners":
                pos[:, :-1], heading[:, :-1] = _corners(rng, cfg.n_pursuers, lim)
        return self._placed(rng, pos, heading, lim)

    def _placed(self, rng: BatchRng, pos: np.ndarray, heading: np.ndarray, lim: float) -> WorldState:
        """The state, with the robots that start too close redrawn: in `uniform` each pursuer too close to
        the evader, in the other layouts (whose pursuers stand where the layout puts them) the evader.
        Redrawing is the last use of this stream, so the number of rounds other environments need does
        not change this environment's numbers."""
        cfg = self.config
        b, r = pos.shape[:2]
        for _ in range(1000):
            too_close = np.linalg.norm(pos[:, :-1] - pos[:, -1:], axis=-1) < cfg.min_start_distance
            if not too_close.any():
                break
            if cfg.start == "uniform":
                redraw = (rng.uniform(r - 1, 2) * 2.0 - 1.0) * lim
                pos[:, :-1] = np.where(too_close[..., None], redraw, pos[:, :-1])
            else:
                redraw = (rng.uniform(2) * 2.0 - 1.0) * lim
                pos[:, -1] = np.where(too_close.any(axis=1)[:, None], redraw, pos[:, -1])
        else:  # pragma: no cover - the config check makes this practically unreachable
            raise RuntimeError(f"could not place the pursuers {cfg.min_start_distance} m from the evader")
        zeros = np.zeros((b, r))
        return WorldState(pos=pos, heading=heading, speed=zeros.copy(), yaw_rate=zeros.copy(),
                          vel=np.zeros((b, r, 2)))

    def reset(self, seeds=None, state: WorldState | None = None) -> np.ndarray:
        """Start new episodes; returns observations (B, N, D).

        seeds: one per environment (or an int: seed, seed+1, …); it seeds both the
        initial state and the environment's random stream. state: start every
        environment from this state instead (a batch of one is broadcast — a GRPO
        group starts from identical states).
        """
        b = self.batch_size
        if seeds is None:
            seeds = np.arange(b, dtype=np.uint64)
        seeds = np.atleast_1d(np.asarray(seeds, dtype=np.uint64))
        if seeds.size == 1 and b > 1:
            seeds = seeds + np.arange(b, dtype=np.uint64)
        if seeds.size != b:
            raise ValueError(f"reset: got {seeds.size} seeds for a batch of {b}")
        if state is None:
            state = self.sample_initial_state(seeds)
        else:
            n_given = state.pos.shape[0]
            if state.pos.shape[1:] != (self.config.n_robots, 2):
                raise ValueError(f"reset: state has robots {state.pos.shape[1:]}, world expects "
                                 f"({self.config.n_robots}, 2)")
            if n_given not in (1, b):
                raise ValueError(f"reset: state batch {n_given} is neither 1 nor {b}")
            state = state.take(np.zeros(b, dtype=int) if n_given == 1 else np.arange(b))
        self.state = state.copy()
        self.rng = BatchRng(seeds ^ np.uint64(0xA5A5A5A5A5A5A5A5))
        self.t[:] = 0
        self.elapsed[:] = 0.0
        self.done[:] = False
        self.captured[:] = False
        self.capture_time[:] = np.nan
        self.contacts[:] = 0
        self._touching = None
        if self.config.tracker is not None:
            self.tracks = TrackedPoses(self.config.tracker, seeds, self.config.dt)
            self.tracks.reset(self.state.pos, self.state.heading)
        self.evader.reset(self.batch_size, seeds, self.config)
        return self.observe()

    def reset_envs(self, mask, seeds) -> np.ndarray:
        """Restart the environments in `mask` (B,) from `seeds` (one per restarted environment, in order),
        the others going on; returns every environment's observations (B, N, D).

        A restarted environment plays exactly the episode `reset` with its seed gives it (its initial
        state, random streams, tracker and evader state); the evader must have `reset_envs` too.
        """
        s = self._require_state()
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.batch_size,):
            raise ValueError(f"reset_envs: mask must have shape ({self.batch_size},), got {mask.shape}")
        rows = np.flatnonzero(mask)
        seeds = np.atleast_1d(np.asarray(seeds, dtype=np.uint64))
        if seeds.shape != rows.shape:
            raise ValueError(f"reset_envs: got {seeds.size} seeds for {rows.size} restarted environments")
        if not hasattr(self.evader, "reset_envs"):
            raise ValueError(f"reset_envs: the evader {getattr(self.evader, 'name', self.evader)!r} cannot restart "
                             f"single environments (it has no reset_envs)")
        if rows.size == 0:
            return self.observe()
        fresh = self.sample_initial_state(seeds)
        for f in dataclasses.fields(WorldState):
            restarted = getattr(s, f.name).copy()
            restarted[rows] = getattr(fresh, f.name)
            setattr(s, f.name, restarted)
        self.rng.reseed(rows, seeds ^ np.uint64(0xA5A5A5A5A5A5A5A5))
        self.t[rows] = 0
        self.elapsed[rows] = 0.0
        self.done[rows] = False
        self.captured[rows] = False
        self.capture_time[rows] = np.nan
        self.contacts[rows] = 0
        if self._touching is not None:
            self._touching[rows] = False
        if self.tracks is not None:
            self.tracks.reset_envs(rows, seeds, fresh.pos, fresh.heading)
        self.evader.reset_envs(mask, seeds, self.config)
        return self.observe()

    def observe(self, layout: str | None = None) -> np.ndarray:
        """The pursuers' observations (B, N, D) in `layout` (default: the config's), through the tracker."""
        s = self._require_state()
        pos, vel, heading = (s.pos, s.vel, s.heading) if self.tracks is None else self.tracks.observed()
        return pursuer_observations(pos, vel, heading, self.config.n_pursuers,
                                    self.config.observation if layout is None else layout)

    def observe_for(self, pursuer, obs: np.ndarray) -> np.ndarray:
        """`obs` (this world's layout) in the layout `pursuer.observation` reads, if it differs."""
        layout = getattr(pursuer, "observation", self.config.observation)
        return obs if layout == self.config.observation else self.observe(layout)

    # ---- dynamics -------------------------------------------------------------------
    def step(self, pursuer_actions: np.ndarray) -> StepResult:
        """One control step: pursuers' actions (B, N, 2) in [−α, α]², the evader's from its policy."""
        cfg = self.config
        s = self._require_state()
        actions = self._check_actions(pursuer_actions, (self.batch_size, cfg.n_pursuers, 2), "pursuer actions")
        evader_action = self._check_actions(self.evader.act(self), (self.batch_size, 2), "evader actions")
        all_actions = np.concatenate([actions, evader_action[:, None, :]], axis=1)
        commands = action_to_command(all_actions, self.profiles.max_frequency, self.profiles.max_offset)
        active = ~self.done
        credit = self.advance(commands, cfg.dt, cfg.substeps)
        if self.tracks is not None:
            self.tracks.update(s.pos, s.heading)
        self.t += active
        terminated = active & self.captured
        truncated = active & ~self.captured & (self.t >= cfg.horizon)
        self.done |= terminated | truncated
        if cfg.capture_credit == "team":
            credit = np.repeat(terminated[:, None], cfg.n_pursuers, axis=1)
        lead = None
        if cfg.distance_lead:  # the evader's point ahead, held inside the pool
            lead = np.clip(s.pos[:, -1] + cfg.distance_lead * s.vel[:, -1], -cfg.half_size, cfg.half_size)
        terms = pursuer_rewards(s.pos[:, : cfg.n_pursuers], s.pos[:, -1], credit.astype(np.float64),
                                cfg.half_size, cfg.boundary_metric, cfg.boundary_weight, cfg.distance_reward,
                                cfg.encirclement_weight, lead)
        terms = {k: v * active[:, None] for k, v in terms.items()}
        return StepResult(self.observe(), terms["total"], terminated, truncated, self.done.copy(), terms)

    def advance(self, commands: np.ndarray, duration: float, substeps: int | None = None) -> np.ndarray:
        """Hold CPG commands (B, R, 2) = (ω Hz, b rad) for `duration` seconds.

        Environments that are done do not move. Capture is checked after every sub-step;
        returns (B, N) booleans: the pursuers within R_c at the moment of a capture that
        happened during this call. The mock radio drives the world through this.
        """
        cfg = self.config
        s = self._require_state()
        commands = np.asarray(commands, dtype=np.float64)
        if commands.shape != (self.batch_size, cfg.n_robots, 2) or not np.isfinite(commands).all():
            raise ValueError(f"commands must be finite with shape {(self.batch_size, cfg.n_robots, 2)}, "
                             f"got shape {commands.shape}")
        if substeps is None:
            substeps = max(1, int(np.ceil(duration / (cfg.dt / cfg.substeps) - 1e-9)))
        h = duration / substeps
        v_target, r_target = command_targets(commands, self.profiles)
        decay = lag_decay(self.profiles, h)
        r2 = cfg.capture_radius**2
        credit = np.zeros((self.batch_size, cfg.n_pursuers), dtype=bool)
        for _ in range(substeps):
            moving = ~self.done & ~self.captured
            if not moving.any():
                break
            noise = ((self.rng.normal(cfg.n_robots), self.rng.normal(cfg.n_robots))
                     if cfg.process_noise else None)
            new = integrate_substep(s.pos, s.heading, s.speed, s.yaw_rate, v_target, r_target, decay,
                                    self.profiles, h, cfg.half_size, noise)
            if cfg.contact:
                new = self._collide(new, s.pos, moving, h)
            if moving.all():
                s.pos, s.heading, s.speed, s.yaw_rate, s.vel = new
            else:
                m = moving[:, None]
                s.pos = np.where(m[..., None], new[0], s.pos)
                s.heading = np.where(m, new[1], s.heading)
                s.speed = np.where(m, new[2], s.speed)
                s.yaw_rate = np.where(m, new[3], s.yaw_rate)
                s.vel = np.where(m[..., None], new[4], s.vel)
            self.elapsed += h * moving
            gap = s.pos[:, : cfg.n_pursuers] - s.pos[:, -1:]
            within = gap[..., 0] ** 2 + gap[..., 1] ** 2 < r2
            caught = moving & within.any(axis=1)
            if caught.any():
                credit |= within & caught[:, None]
                self.captured |= caught
                self.capture_time = np.where(caught, self.elapsed, self.capture_time)
        s.heading = wrap_angle(s.heading)
        return credit

    def _collide(self, new: tuple, pos: np.ndarray, moving: np.ndarray, h: float) -> tuple:
        """The sub-step's result with the bodies parted (velocities from the parted positions); counts
        every pair of a moving environment that came into touch."""
        parted, touching = separate_bodies(new[0], self.profiles.body_width, self.config.half_size
                                           - self.profiles.body_radius)
        touching &= moving[:, None]
        began = touching if self._touching is None else touching & ~self._touching
        self.contacts += began.sum(axis=1)
        self._touching = touching
        return (parted, *new[1:4], (parted - pos) / h)

    # ---- helpers --------------------------------------------------------------------
    def _require_state(self) -> WorldState:
        if self.state is None:
            raise RuntimeError("call reset() before stepping or observing the world")
        return self.state

    @staticmethod
    def _check_actions(actions, shape, what) -> np.ndarray:
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != shape:
            raise ValueError(f"{what} must have shape {shape}, got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"{what} contain NaN or infinite values")
        return np.clip(a, -ACTION_BOUND, ACTION_BOUND)


def _lineup(rng: BatchRng, n: int, lim: float) -> tuple[np.ndarray, np.ndarray]:
    """Positions (B, N+1, 2) and headings: the pursuers evenly along a wall drawn per seed, facing in,
    the evader anywhere in the far half."""
    along, across, turn = rng.uniform(), rng.uniform(), rng.uniform()
    b = along.size
    pos = np.empty((b, n + 1, 2))
    pos[:, :n, 0] = lim * (2.0 * np.arange(n) + 1.0 - n) / n  # wall y = −lim, before the turn
    pos[:, :n, 1] = -lim
    pos[:, n] = np.stack([(2.0 * along - 1.0) * lim, across * lim], axis=-1)
    heading = np.empty((b, n + 1))
    heading[:, :n] = 0.5 * np.pi
    heading[:, n] = (2.0 * rng.uniform() - 1.0) * np.pi
    quarter = np.minimum((turn * 4).astype(np.int64), 3)  # the wall: a quarter turn of the pool, 0–3
    return _quarter_turn(pos, quarter), wrap_angle(heading + 0.5 * np.pi * quarter[:, None])


def _corners(rng: BatchRng, n: int, lim: float) -> tuple[np.ndarray, np.ndarray]:
    """Pursuer positions (B, N, 2) in distinct corners facing the centre (a random order per seed), the
    fifth and sixth at the midpoints of two facing walls."""
    spots = np.array([[lim, lim], [-lim, lim], [-lim, -lim], [lim, -lim], [lim, 0.0], [-lim, 0.0]])
    order = np.argsort(rng.uniform(4), axis=1)  # a random permutation of the corners
    pos = spots[np.concatenate([order, np.tile([4, 5], (order.shape[0], 1))], axis=1)[:, :n]]
    return pos, np.arctan2(-pos[..., 1], -pos[..., 0])


def _around_the_centre(rng: BatchRng, n: int, lim: float) -> tuple[np.ndarray, np.ndarray]:
    """Positions (B, N+1, 2) and headings: the evader at the centre, heading drawn; the pursuers at evenly
    spread bearings (turned by a random angle) where those bearings meet the margin's square, facing it."""
    offset, evader_heading = rng.uniform(), rng.uniform()
    bearing = 2.0 * np.pi * (offset[:, None] + np.arange(n) / n)
    direction = np.stack([np.cos(bearing), np.sin(bearing)], axis=-1)
    reach = lim / np.abs(direction).max(axis=-1)
    pos = np.zeros((offset.size, n + 1, 2))
    pos[:, :n] = direction * reach[..., None]
    heading = np.concatenate([wrap_angle(bearing + np.pi), ((2.0 * evader_heading - 1.0) * np.pi)[:, None]], axis=1)
    return pos, heading


def _quarter_turn(pos: np.ndarray, quarter: np.ndarray) -> np.ndarray:
    """pos (B, R, 2) turned anticlockwise by quarter[b] × 90° about the centre (exactly)."""
    x, y = pos[..., 0], pos[..., 1]
    q = quarter[:, None]
    return np.stack([np.choose(q % 4, [x, -y, -x, y]), np.choose(q % 4, [y, x, -y, -x])], axis=-1)

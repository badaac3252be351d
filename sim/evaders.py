"""Evader policies behind one interface.

An evader policy has `reset(batch_size, seeds, config)` at the start of episodes,
`reset_envs(mask, seeds, config)` when some environments of the batch restart while the
others go on (PoolWorld.reset_envs), and `act(world) -> actions (B, 2)` in [−α, α]² each
control step, reading the robots' poses from `world.state` (what the overhead tracker also
provides). The learned
(DDPG) evader of the paper (models/ddpg_evader.py trains it) runs as an exported ONNX
graph behind the same interface: `learned` is the shipped one (the package that ships it declares
its file under the entry-point group EVADER_GRAPHS: models/shipped.py), `learned:PATH` another.

Scripted evaders, all on the evader's own motion profile at full throttle through the
shared steering law (the evader is the faster robot: 0.3 against 0.2 m/s, sim/motion.py),
randomised per environment from its seed (sim/rng.py):

  for training    `juke`    turns sharply across a pursuer's line when it closes in
                  `maxmin`  the turn whose worst moment over a look-ahead keeps farthest from
                            every pursuer's reach, its own turning time included
                  `gap`     heads for the widest opening between the pursuers (through the gap of a pincer)
                  `switch`  one of heuristic, juke, maxmin, gap, changing to another at a random step
  held out        `wall`    runs laps along the walls, cutting the corners, reversing away from pursuers
                  `feint`   fakes a swerve to one side, then breaks hard the other way

The held-out evaders (HELD_OUT_EVADERS) are for evaluation only: `make_evader` builds them,
`check_training_evader` refuses them, and the trainer's config (models/magrpo.py) calls it
for every evader it trains on, evaluates or selects by.
"""

from __future__ import annotations

import copy
import functools
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np

from ..graphs import open_graph
from .motion import ACTION_BOUND, wrap_angle
from .observation import EVADER_LAYOUT, evader_observations
from .rng import BatchRng
from .steering import steer


class Restartable:
    """`reset_envs` for an evader whose per-environment state is the arrays and streams (BatchRng) named in
    `per_env`, as `reset` sets them: the restarted environments get the state a reset of those alone gives."""

    per_env: tuple[str, ...] = ()

    def reset_envs(self, mask, seeds, config) -> None:
        if not self.per_env:
            return
        rows = np.flatnonzero(mask)
        fresh = self._copy()
        fresh.reset(rows.size, seeds, config)
        self._take_rows(rows, fresh)

    def _copy(self):
        return copy.copy(self)

    def _take_rows(self, rows: np.ndarray, fresh) -> None:
        for name in self.per_env:
            mine, theirs = getattr(self, name), getattr(fresh, name)
            if isinstance(mine, BatchRng):
                mine.state[rows] = theirs.state
            else:
                mine[rows] = theirs


class RandomEvader(Restartable):
    """Smoothly varying random CPG commands: an Ornstein–Uhlenbeck process in action space.

    a ← a + θ (μ − a) dt + σ √dt ξ, clipped to [−α, α]²; μ keeps the tail beating
    (mean throttle 75 %) and the offset wanders around straight ahead.
    """

    name = "random"
    per_env = ("rng", "action")

    def __init__(self, reversion: float = 0.5, volatility: float = 1.5):
        self.reversion = reversion
        self.volatility = volatility
        self.mean = np.array([0.5 * ACTION_BOUND, 0.0])
        self.action = None
        self.rng = None

    def reset(self, batch_size: int, seeds, config) -> None:
        self.rng = BatchRng(np.asarray(seeds, dtype=np.uint64) ^ np.uint64(0x5EED0E7A))
        self.action = self.mean + (self.rng.uniform(2) * 2.0 - 1.0) * ACTION_BOUND * 0.5
        self.dt = config.dt

    def act(self, world) -> np.ndarray:
        xi = self.rng.normal(2)
        self.action = self.action + self.reversion * (self.mean - self.action) * self.dt \
            + self.volatility * np.sqrt(self.dt) * xi
        self.action = np.clip(self.action, -ACTION_BOUND, ACTION_BOUND)
        return self.action.copy()


class FleeEvader(Restartable):
    """A strong heuristic flee evader: away from the pursuers, away from the walls, at full speed.

    Each step it scores K candidate headings by looking ahead: the evader swims each
    heading at its top speed for τ seconds (held inside the pool), every pursuer
    closes straight in at its own top speed; the score is the smallest predicted
    pursuer distance, averaged over the look-ahead times, minus a penalty for ending
    within `wall_margin` of a wall, with a small preference for the current heading
    (no dithering). The best heading is then steered with the shared steering law.
    """

    name = "heuristic"

    def __init__(self, n_candidates: int = 24, lookahead=(1.0, 2.5, 4.0), wall_margin: float = 0.5,
                 wall_weight: float = 1.5, turn_weight: float = 0.05):
        self.angles = np.linspace(-np.pi, np.pi, n_candidates, endpoint=False)
        self.lookahead = np.asarray(lookahead, dtype=np.float64)
        # Unit-speed displacements (T, K) for each look-ahead time and candidate heading.
        self._times = self.lookahead.astype(np.float32)[:, None]
        self._reach_x = (self.lookahead[:, None] * np.cos(self.angles)).astype(np.float32)
        self._reach_y = (self.lookahead[:, None] * np.sin(self.angles)).astype(np.float32)
        self.wall_margin = wall_margin
        self.wall_weight = wall_weight
        self.turn_weight = turn_weight

    def reset(self, batch_size: int, seeds, config) -> None:
        pass

    def act(self, world) -> np.ndarray:
        cfg, s = world.config, world.state
        n = cfg.n_pursuers
        e_pos, e_head = s.pos[:, n], s.heading[:, n]
        p_pos = s.pos[:, :n]
        v_e, v_p = cfg.evader_profile.max_speed, cfg.pursuer_profile.max_speed
        limit = cfg.half_size - cfg.evader_profile.body_radius
        # Predicted evader positions (B, T, K) for every look-ahead time and heading,
        # in float32: the scores only rank headings, and this is the hot loop of training.
        e32, p32 = e_pos.astype(np.float32), p_pos.astype(np.float32)
        fx = e32[:, 0, None, None] + self._reach_x * v_e
        fy = e32[:, 1, None, None] + self._reach_y * v_e
        np.clip(fx, -limit, limit, out=fx)
        np.clip(fy, -limit, limit, out=fy)
        # Pursuers close straight in on each predicted position: gap (B, T, K) to the nearest.
        nearest = None
        for j in range(n):
            d2 = np.square(fx - p32[:, j, 0, None, None])
            d2 += np.square(fy - p32[:, j, 1, None, None])
            nearest = d2 if nearest is None else np.minimum(nearest, d2, out=nearest)
        gap = np.sqrt(nearest, out=nearest)
        gap -= np.float32(v_p) * self._times
        np.maximum(gap, 0.0, out=gap)
        score = gap.mean(axis=1, dtype=np.float64)  # (B, K)
        wall_gap = limit - np.maximum(np.abs(fx[:, -1]), np.abs(fy[:, -1]))  # (B, K)
        score -= self.wall_weight * np.maximum(self.wall_margin - wall_gap, 0.0)
        turn = np.abs(wrap_angle(self.angles[None] - e_head[:, None]))
        score -= self.turn_weight * turn
        best = self.angles[np.argmax(score, axis=1)]
        return steer(e_head, best)


# ---- scripted evaders (module docstring) --------------------------------------------------
def _poses(world):
    """config, evader position (B, 2) and heading (B,), pursuers' positions and velocities (B, N, 2), the
    wall limit of the evader's centre."""
    cfg, s = world.config, world.state
    n = cfg.n_pursuers
    return cfg, s.pos[:, n], s.heading[:, n], s.pos[:, :n], s.vel[:, :n], cfg.half_size - cfg.evader_profile.body_radius


def _away(e_pos: np.ndarray, p_pos: np.ndarray, limit: float, wall_range: float = 0.8) -> np.ndarray:
    """Heading (B,) away from the pursuers (each pushing by 1/distance) and off the walls within wall_range."""
    off = e_pos[:, None] - p_pos
    push = (off / np.maximum(np.sum(off * off, axis=-1), 1e-6)[..., None]).sum(axis=1)
    for axis in (0, 1):
        low, high = np.maximum(limit + e_pos[:, axis], 0.05), np.maximum(limit - e_pos[:, axis], 0.05)
        push[:, axis] += np.maximum(1.0 / low - 1.0 / wall_range, 0.0) - np.maximum(1.0 / high - 1.0 / wall_range, 0.0)
    return np.arctan2(push[:, 1], push[:, 0])


def _room(e_pos: np.ndarray, heading: np.ndarray, limit: float) -> np.ndarray:
    """How far the evader can swim along `heading` (same shape, or broadcast) before a wall, in m."""
    room = np.full(np.broadcast(e_pos[..., 0], heading).shape, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis, direction in ((0, np.cos(heading)), (1, np.sin(heading))):
            to_wall = (np.sign(direction) * limit - e_pos[..., axis]) / direction
            room = np.minimum(room, np.where(np.abs(direction) > 1e-9, to_wall, np.inf))
    return np.maximum(room, 0.0)


def _nearest(e_pos: np.ndarray, p_pos: np.ndarray, p_vel: np.ndarray):
    """The nearest pursuer's offset to the evader (B, 2), its velocity (B, 2) and distance (B,)."""
    off = e_pos[:, None] - p_pos
    dist = np.linalg.norm(off, axis=-1)
    j = np.argmin(dist, axis=1)[:, None, None]
    return (np.take_along_axis(off, j, 1)[:, 0], np.take_along_axis(p_vel, j, 1)[:, 0],
            np.take_along_axis(dist, j[..., 0], 1)[:, 0])


def _seeded(seeds, salt: int) -> BatchRng:
    return BatchRng(np.asarray(seeds, dtype=np.uint64) ^ np.uint64(salt))


class JukeEvader(Restartable):
    """Swims away from the pursuers; when the nearest one closes within its trigger distance, jukes.

    A juke is a sharp turn across that pursuer's line: `angle` (± `spread`, drawn per juke) off
    straight away from it, to the side its velocity does not lead to (the side with more room
    before a wall if that one is blocked), held for `hold` steps, then `rest` steps of fleeing
    before the next. The trigger distance is drawn per episode in `trigger`.
    """

    name = "juke"
    per_env = ("rng", "trigger", "left", "resting", "heading")

    def __init__(self, trigger=(0.6, 1.0), angle: float = 1.3, spread: float = 0.3, hold: int = 3, rest: int = 2,
                 min_room: float = 0.5):
        self.trigger_range, self.angle, self.spread = trigger, angle, spread
        self.hold, self.rest, self.min_room = hold, rest, min_room

    def reset(self, batch_size: int, seeds, config) -> None:
        self.rng = _seeded(seeds, 0x10CE)
        low, high = self.trigger_range
        self.trigger = low + (high - low) * self.rng.uniform()
        self.left = np.zeros(batch_size, dtype=np.int64)  # steps of the current juke left
        self.resting = np.zeros(batch_size, dtype=np.int64)
        self.heading = np.zeros(batch_size)

    def act(self, world) -> np.ndarray:
        _, e_pos, e_head, p_pos, p_vel, limit = _poses(world)
        u = self.rng.uniform(2)  # drawn every step: an environment's numbers never depend on its branch
        off, vel, dist = _nearest(e_pos, p_pos, p_vel)
        start = (self.left == 0) & (self.resting == 0) & (dist < self.trigger)
        lead = off[:, 0] * vel[:, 1] - off[:, 1] * vel[:, 0]  # > 0: the pursuer heads to the evader's left
        side = np.where(lead > 0, -1.0, np.where(lead < 0, 1.0, np.where(u[:, 0] < 0.5, -1.0, 1.0)))
        away = np.arctan2(off[:, 1], off[:, 0])
        turn = self.angle + self.spread * (2.0 * u[:, 1] - 1.0)
        room = _room(e_pos, away + side * turn, limit)
        other = _room(e_pos, away - side * turn, limit)
        side = np.where((room < self.min_room) & (other > room), -side, side)
        self.heading = np.where(start, wrap_angle(away + side * turn), self.heading)
        self.left = np.where(start, self.hold, self.left)
        juking = self.left > 0
        self.resting = np.where(juking & (self.left == 1), self.rest, np.maximum(self.resting - ~juking, 0))
        self.left = np.maximum(self.left - 1, 0)
        return steer(e_head, np.where(juking, self.heading, _away(e_pos, p_pos, limit)))


class MaxMinEvader(Restartable):
    """The turn whose worst moment over a look-ahead keeps farthest from every pursuer's reach.

    Candidates: turn by Δ (one of `n_turns` over the circle) at the turn-rate limit, then swim
    straight, at top speed, held inside the pool. A pursuer may be anywhere within v_p·t of where
    it is now; a candidate scores the smallest gap (distance − v_p·t) to any pursuer at any of
    `n_times` moments up to `horizon` s, minus a penalty for ending within `wall_margin` of a wall
    and a small one per radian of turn.
    """

    name = "maxmin"

    def __init__(self, n_turns: int = 16, horizon: float = 8.0, n_times: int = 16, wall_margin: float = 0.4,
                 wall_weight: float = 1.0, turn_weight: float = 0.02):
        self.turns = np.linspace(-np.pi, np.pi, n_turns, endpoint=False)
        self.times = np.linspace(horizon / n_times, horizon, n_times)
        self.wall_margin, self.wall_weight, self.turn_weight = wall_margin, wall_weight, turn_weight

    def reset(self, batch_size: int, seeds, config) -> None:
        pass

    def _paths(self, speed: float, yaw_rate: float) -> tuple[np.ndarray, np.ndarray]:
        """Displacements (T, K) in the evader's body frame (forward, left) along every candidate."""
        t, turn = self.times[:, None], self.turns[None, :]
        t_turn = np.abs(turn) / yaw_rate
        arc = np.minimum(t, t_turn)
        side = np.where(turn < 0, -1.0, 1.0)
        forward = speed / yaw_rate * np.sin(yaw_rate * arc)
        left = side * speed / yaw_rate * (1.0 - np.cos(yaw_rate * arc))
        straight = speed * np.maximum(t - t_turn, 0.0)
        return forward + straight * np.cos(turn), left + straight * np.sin(turn)

    def act(self, world) -> np.ndarray:
        cfg, e_pos, e_head, p_pos, _, limit = _poses(world)
        forward, left = (a.astype(np.float32) for a in
                         self._paths(cfg.evader_profile.max_speed, cfg.evader_profile.max_yaw_rate))
        c, s = np.cos(e_head).astype(np.float32)[:, None, None], np.sin(e_head).astype(np.float32)[:, None, None]
        fx = np.clip(e_pos[:, 0, None, None].astype(np.float32) + c * forward - s * left, -limit, limit)
        fy = np.clip(e_pos[:, 1, None, None].astype(np.float32) + s * forward + c * left, -limit, limit)
        nearest = None
        for j in range(p_pos.shape[1]):
            d2 = np.square(fx - p_pos[:, j, 0, None, None].astype(np.float32))
            d2 += np.square(fy - p_pos[:, j, 1, None, None].astype(np.float32))
            nearest = d2 if nearest is None else np.minimum(nearest, d2, out=nearest)
        gap = np.sqrt(nearest) - np.float32(cfg.pursuer_profile.max_speed) * self.times.astype(np.float32)[:, None]
        score = gap.min(axis=1).astype(np.float64)  # (B, K)
        wall_gap = limit - np.maximum(np.abs(fx[:, -1]), np.abs(fy[:, -1]))
        score -= self.wall_weight * np.maximum(self.wall_margin - wall_gap, 0.0)
        score -= self.turn_weight * np.abs(self.turns)
        return steer(e_head, e_head + self.turns[np.argmax(score, axis=1)])


class GapEvader(Restartable):
    """Heads for the widest opening between the pursuers, as seen from the evader: through the gap
    between two pursuers closing from either side, straight away from a team on one side.

    The pursuers' bearings split the circle into openings; the evader aims along the bisector of
    the one with the best score: its angular width times the room before a wall along the
    bisector (up to `wall_range` m).
    """

    name = "gap"

    def __init__(self, wall_range: float = 1.0):
        self.wall_range = wall_range

    def reset(self, batch_size: int, seeds, config) -> None:
        pass

    def act(self, world) -> np.ndarray:
        _, e_pos, e_head, p_pos, _, limit = _poses(world)
        off = p_pos - e_pos[:, None]
        bearing = np.sort(np.arctan2(off[..., 1], off[..., 0]), axis=1)
        width = np.diff(np.concatenate([bearing, bearing[:, :1] + 2.0 * np.pi], axis=1), axis=1)  # opening k: k → k+1
        bisector = wrap_angle(bearing + 0.5 * width)
        score = width * np.minimum(_room(e_pos[:, None], bisector, limit) / self.wall_range, 1.0)
        return steer(e_head, np.take_along_axis(bisector, np.argmax(score, axis=1)[:, None], 1)[:, 0])


class SwitchEvader(Restartable):
    """Plays one of `heuristic`, `juke`, `maxmin`, `gap` and changes to another at a random step.

    Both strategies and the switching step (uniform in `switch_steps`) are drawn per episode; every
    strategy runs every step (each keeps its own state), and the episode's current one is played.
    """

    name = "switch"
    per_env = ("first", "second", "switch_at", "steps")

    def __init__(self, switch_steps=(10, 40)):
        self.strategies = [FleeEvader(), JukeEvader(), MaxMinEvader(), GapEvader()]
        self.switch_steps = switch_steps

    def reset(self, batch_size: int, seeds, config) -> None:
        u = _seeded(seeds, 0x5A17C4).uniform(3)
        k = len(self.strategies)
        self.first = np.minimum((u[:, 0] * k).astype(np.int64), k - 1)
        self.second = (self.first + 1 + np.minimum((u[:, 1] * (k - 1)).astype(np.int64), k - 2)) % k
        low, high = self.switch_steps
        self.switch_at = low + np.minimum((u[:, 2] * (high - low + 1)).astype(np.int64), high - low)
        self.steps = np.zeros(batch_size, dtype=np.int64)
        for strategy in self.strategies:
            strategy.reset(batch_size, seeds, config)

    def _copy(self):
        fresh = copy.copy(self)
        fresh.strategies = [strategy._copy() for strategy in self.strategies]
        return fresh

    def _take_rows(self, rows: np.ndarray, fresh) -> None:
        super()._take_rows(rows, fresh)
        for strategy, theirs in zip(self.strategies, fresh.strategies):
            strategy._take_rows(rows, theirs)

    def act(self, world) -> np.ndarray:
        actions = np.stack([strategy.act(world) for strategy in self.strategies])
        current = np.where(self.steps < self.switch_at, self.first, self.second)
        self.steps += 1
        return actions[current, np.arange(actions.shape[1])]


class WallEvader(Restartable):
    """Runs laps along the walls `margin` m inside them, cutting the corners (held out of training).

    Each step it aims at the point `lookahead` m further along the lap in either direction and
    takes the direction whose point keeps farther from the pursuers' reach by the time it gets there
    (distance − v_p · time), with `hysteresis` m in favour of the direction it runs now; the first
    direction is drawn per episode.
    """

    name = "wall"
    per_env = ("direction",)

    def __init__(self, margin: float = 0.4, lookahead: float = 0.8, hysteresis: float = 0.2):
        self.margin, self.lookahead, self.hysteresis = margin, lookahead, hysteresis

    def reset(self, batch_size: int, seeds, config) -> None:
        self.direction = np.where(_seeded(seeds, 0x3A11).uniform() < 0.5, -1.0, 1.0)

    @staticmethod
    def _lap_position(p: np.ndarray, a: float) -> np.ndarray:
        """Arc length (B,) along the square lap of half side a, anticlockwise from (a, −a), of p's nearest point."""
        x, y = np.clip(p[:, 0], -a, a), np.clip(p[:, 1], -a, a)
        on_x = np.abs(p[:, 0]) >= np.abs(p[:, 1])
        return np.where(on_x, np.where(p[:, 0] >= 0, y + a, 5 * a - y), np.where(p[:, 1] >= 0, 3 * a - x, 7 * a + x))

    @staticmethod
    def _lap_point(s: np.ndarray, a: float) -> np.ndarray:
        """The point (B, 2) at arc length s along the lap (inverse of _lap_position)."""
        s = np.mod(s, 8 * a)
        side, t = np.minimum((s // (2 * a)).astype(np.int64), 3), np.mod(s, 2 * a) - a
        x = np.choose(side, [np.full_like(t, a), -t, np.full_like(t, -a), t])
        y = np.choose(side, [t, np.full_like(t, a), -t, np.full_like(t, -a)])
        return np.stack([x, y], axis=-1)

    def act(self, world) -> np.ndarray:
        cfg, e_pos, e_head, p_pos, _, limit = _poses(world)
        a = limit - self.margin
        s = self._lap_position(e_pos, a)
        scores, targets = [], []
        for direction in (1.0, -1.0):
            target = self._lap_point(s + direction * self.lookahead, a)
            time = np.linalg.norm(target - e_pos, axis=-1) / cfg.evader_profile.max_speed
            reach = np.linalg.norm(target[:, None] - p_pos, axis=-1).min(axis=1) - cfg.pursuer_profile.max_speed * time
            scores.append(reach + self.hysteresis * (self.direction == direction))
            targets.append(target)
        self.direction = np.where(scores[0] >= scores[1], 1.0, -1.0)
        target = np.where((self.direction == 1.0)[:, None], targets[0], targets[1])
        return steer(e_head, np.arctan2(target[:, 1] - e_pos[:, 1], target[:, 0] - e_pos[:, 0]))


class FeintEvader(Restartable):
    """Fakes a swerve, then breaks the other way (held out of training).

    It flees (away from the pursuers and the walls); when the nearest pursuer comes within its
    trigger distance (drawn per episode in `trigger`) it swerves `feint_angle` to a random side of
    that flight for `feint_steps` steps, breaks `break_angle` to the other side for `break_steps`,
    then flees for `rest_steps` before the next feint. A swerve with less than `min_room` m before a
    wall is not taken (it flees instead).
    """

    name = "feint"
    per_env = ("rng", "trigger", "phase", "left", "side")

    def __init__(self, trigger=(0.9, 1.4), feint_angle: float = 1.0, break_angle: float = 1.4, feint_steps: int = 2,
                 break_steps: int = 3, rest_steps: int = 2, min_room: float = 0.4):
        self.trigger_range, self.feint_angle, self.break_angle = trigger, feint_angle, break_angle
        self.feint_steps, self.break_steps, self.rest_steps, self.min_room = feint_steps, break_steps, rest_steps, min_room

    def reset(self, batch_size: int, seeds, config) -> None:
        self.rng = _seeded(seeds, 0xFE1A7)
        low, high = self.trigger_range
        self.trigger = low + (high - low) * self.rng.uniform()
        self.phase = np.zeros(batch_size, dtype=np.int64)  # 0 flee, 1 feint, 2 break
        self.left = np.zeros(batch_size, dtype=np.int64)  # steps of the phase left (of the rest, in phase 0)
        self.side = np.ones(batch_size)

    def act(self, world) -> np.ndarray:
        _, e_pos, e_head, p_pos, p_vel, limit = _poses(world)
        u = self.rng.uniform()
        _, _, dist = _nearest(e_pos, p_pos, p_vel)
        start = (self.phase == 0) & (self.left == 0) & (dist < self.trigger)
        self.side = np.where(start, np.where(u < 0.5, -1.0, 1.0), self.side)
        self.phase = np.where(start, 1, self.phase)
        self.left = np.where(start, self.feint_steps, self.left)
        away = _away(e_pos, p_pos, limit)
        swerve = np.choose(self.phase, [np.zeros_like(away), self.side * self.feint_angle, -self.side * self.break_angle])
        heading = away + swerve
        heading = np.where(_room(e_pos, heading, limit) < self.min_room, away, heading)
        self.left = np.maximum(self.left - 1, 0)
        ends = (self.phase > 0) & (self.left == 0)
        self.left = np.where(ends, np.where(self.phase == 1, self.break_steps, self.rest_steps), self.left)
        self.phase = np.where(ends, (self.phase + 1) % 3, self.phase)
        return steer(e_head, heading)


EVADER_GRAPHS = "sharkswarm.evader_graphs"  # entry-point group: a learned evader's name → its shipped graph


@functools.cache
def shipped_learned_graph() -> Path:
    """The graph file the bare name "learned" stands for, as the package that ships it declares it
    (entry point `learned` of EVADER_GRAPHS; pyproject.toml points it at models/shipped.py)."""
    found = entry_points(group=EVADER_GRAPHS, name=LearnedEvader.name)
    if not found:
        raise ValueError(f"evader 'learned': no installed package declares the shipped learned evader's graph "
                         f"(entry-point group {EVADER_GRAPHS!r}; is sharkswarm installed?); name a graph as "
                         f"'learned:PATH'")
    return Path(next(iter(found)).load())


class LearnedEvader(Restartable):
    """A learned evader: an exported actor graph (obs "evader-v1" → action), deterministic.

    The graph's model card must say role = evader and observation layout evader-v1
    (sim/observation.py `evader_observations`); onnxruntime only, no torch.
    """

    name = "learned"

    def __init__(self, path: str | Path):
        graph = open_graph(path, "learned evader graph")
        self.session, card = graph.session, graph.card_dict()
        try:
            role, layout = card["role"], card["observation"].get("layout")
        except (KeyError, TypeError, AttributeError):
            raise ValueError(f"{str(path)!r} has no readable sharkswarm model card") from None
        if role != "evader" or layout != EVADER_LAYOUT:
            raise ValueError(f"{str(path)!r} is a {role} policy on observation {layout!r}, not an evader "
                             f"on {EVADER_LAYOUT!r}")
        self.path, self.card = graph.path, card

    def reset(self, batch_size: int, seeds, config) -> None:
        pass

    def act(self, world) -> np.ndarray:
        s = world.state
        obs = evader_observations(s.pos, s.vel, s.heading, world.config.n_pursuers).astype(np.float32)
        (action,) = self.session.run(["action"], {"evader_obs": obs})
        return np.clip(action.astype(np.float64), -ACTION_BOUND, ACTION_BOUND)


class EvaderMix:
    """Several evader policies in one batch: environment b is played by evaders[assignment[b]].

    Each policy sees only its own environments (a world view of those rows), so a batch mixes
    opponents at the cost of running each policy once on its share.
    """

    name = "mix"

    def __init__(self, evaders: list, assignment):
        self.evaders = list(evaders)
        self.assignment = np.asarray(assignment)
        if self.assignment.ndim != 1 or not np.isin(self.assignment, np.arange(len(self.evaders))).all():
            raise ValueError(f"evader mix: every environment's assignment must index one of "
                             f"{len(self.evaders)} evaders, got {self.assignment!r}")
        self.rows = [np.flatnonzero(self.assignment == k) for k in range(len(self.evaders))]

    def reset(self, batch_size: int, seeds, config) -> None:
        if batch_size != len(self.assignment):
            raise ValueError(f"evader mix: assigned {len(self.assignment)} environments, the batch has {batch_size}")
        seeds = np.asarray(seeds)
        for evader, rows in zip(self.evaders, self.rows):
            if len(rows):
                evader.reset(len(rows), seeds[rows], config)

    def reset_envs(self, mask, seeds, config) -> None:
        restarted = np.zeros(len(self.assignment), dtype=np.uint64)
        restarted[mask] = seeds
        for evader, rows in zip(self.evaders, self.rows):
            if mask[rows].any():
                evader.reset_envs(mask[rows], restarted[rows][mask[rows]], config)

    def act(self, world) -> np.ndarray:
        actions = np.zeros((len(self.assignment), 2))
        for evader, rows in zip(self.evaders, self.rows):
            if len(rows):
                actions[rows] = evader.act(_WorldRows(world.config, world.state.take(rows)))
        return actions


class EvaderTurns:
    """Each environment's episodes take the evaders `names` in turn: environment b's k-th episode since
    `reset` is played by names[(b + k) % len(names)], whether the batch restarts together (`reset`, k = 0)
    or one environment at a time (`reset_envs`). Every policy plays the whole batch (each keeps the
    state of every environment, so that one can restart alone), and each environment gets its turn's."""

    name = "turns"

    def __init__(self, names: list[str]):
        if not names:
            raise ValueError("evader turns: give at least one evader name")
        kinds = list(dict.fromkeys(names))
        self.names, self.policies = list(names), [make_evader(k) for k in kinds]
        self.order = np.array([kinds.index(n) for n in names])
        self.turn = self.playing = None

    def reset(self, batch_size: int, seeds, config) -> None:
        self.turn = np.arange(batch_size)
        self.playing = self.order[self.turn % len(self.order)]
        for policy in self.policies:
            policy.reset(batch_size, seeds, config)

    def reset_envs(self, mask, seeds, config) -> None:
        self.turn = self.turn + mask
        self.playing = self.order[self.turn % len(self.order)]
        for policy in self.policies:
            policy.reset_envs(mask, seeds, config)

    def evaders(self) -> list[str]:
        """The name of the evader each environment plays now."""
        return [self.names[t % len(self.names)] for t in self.turn]

    def act(self, world) -> np.ndarray:
        actions = np.stack([policy.act(world) for policy in self.policies])
        return actions[self.playing, np.arange(actions.shape[1])]


class _WorldRows:
    """What an evader policy reads of a world (its config and state), for some of its environments."""

    def __init__(self, config, state):
        self.config, self.state = config, state


EVADERS = {cls.name: cls for cls in (RandomEvader, FleeEvader, LearnedEvader, JukeEvader, MaxMinEvader, GapEvader,
                                     SwitchEvader, WallEvader, FeintEvader)}
HELD_OUT_EVADERS = (WallEvader.name, FeintEvader.name)  # evaluation only: never trained, selected or tuned on


def check_evader(name: str) -> str:
    """The name, or ValueError: one of EVADERS, or "learned:PATH" (a learned evader's graph)."""
    if name not in EVADERS and not name.startswith(LearnedEvader.name + ":"):
        raise ValueError(f"unknown evader {name!r}; choose from {sorted(EVADERS)} or 'learned:PATH'")
    return name


def check_training_evader(name: str, field: str = "evader") -> str:
    """check_evader, and ValueError naming `field` for a held-out evader (HELD_OUT_EVADERS)."""
    if check_evader(name) in HELD_OUT_EVADERS:
        raise ValueError(f"{field}: evader {name!r} is held out for evaluation (held out: {list(HELD_OUT_EVADERS)}); "
                         f"training, selection and tuning may use {sorted(set(EVADERS) - set(HELD_OUT_EVADERS))} "
                         f"or 'learned:PATH'")
    return name


def learned_evader_graph(name: str) -> Path | None:
    """The graph file a learned evader's name stands for ("learned": the shipped one); None for the others."""
    kind, _, path = check_evader(name).partition(":")
    if kind != LearnedEvader.name:
        return None
    return Path(path) if path else shipped_learned_graph()


def make_evader(name: str):
    """An evader policy by name: one of EVADERS ("learned": the shipped graph) or "learned:PATH"."""
    graph = learned_evader_graph(name)
    return LearnedEvader(graph) if graph else EVADERS[name]()

"""Evader policies behind one interface.

An evader policy has `reset(batch_size, seeds, config)` at the start of episodes and
`act(world) -> actions (B, 2)` in [−α, α]² each control step, reading the robots'
poses from `world.state` (what the overhead tracker also provides). The learned
(DDPG) evader of the paper (models/ddpg_evader.py trains it) runs as an exported ONNX
graph behind the same interface: `learned` is the shipped one, `learned:PATH` another.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .motion import ACTION_BOUND, wrap_angle
from .observation import EVADER_LAYOUT, evader_observations
from .rng import BatchRng
from .steering import steer


class RandomEvader:
    """Smoothly varying random CPG commands: an Ornstein–Uhlenbeck process in action space.

    a ← a + θ (μ − a) dt + σ √dt ξ, clipped to [−α, α]²; μ keeps the tail beating
    (mean throttle 75 %) and the offset wanders around straight ahead.
    """

    name = "random"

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


class FleeEvader:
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


CARD_KEY = "sharkswarm.model_card"  # models/model_card.py
SHIPPED_EVADER = Path(__file__).resolve().parents[1] / "models" / "policies" / "evader_ddpg.onnx"


class LearnedEvader:
    """A learned evader: an exported actor graph (obs "evader-v1" → action), deterministic.

    The graph's model card must say role = evader and observation layout evader-v1
    (sim/observation.py `evader_observations`); onnxruntime only, no torch.
    """

    name = "learned"

    def __init__(self, path: str | Path = SHIPPED_EVADER):
        import onnxruntime as ort

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"learned evader graph {str(path)!r} does not exist")
        options = ort.SessionOptions()
        options.intra_op_num_threads = options.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(path.read_bytes(), options, providers=["CPUExecutionProvider"])
        except Exception as err:  # onnxruntime raises its own exception types
            raise ValueError(f"{str(path)!r} is not a loadable ONNX graph: {err}") from None
        try:
            card = json.loads(self.session.get_modelmeta().custom_metadata_map[CARD_KEY])
            role, layout = card["role"], card["observation"].get("layout")
        except (KeyError, TypeError, ValueError, AttributeError):
            raise ValueError(f"{str(path)!r} has no readable sharkswarm model card") from None
        if role != "evader" or layout != EVADER_LAYOUT:
            raise ValueError(f"{str(path)!r} is a {role} policy on observation {layout!r}, not an evader "
                             f"on {EVADER_LAYOUT!r}")
        self.path, self.card = path, card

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

    def act(self, world) -> np.ndarray:
        actions = np.zeros((len(self.assignment), 2))
        for evader, rows in zip(self.evaders, self.rows):
            if len(rows):
                actions[rows] = evader.act(_WorldRows(world.config, world.state.take(rows)))
        return actions


class _WorldRows:
    """What an evader policy reads of a world (its config and state), for some of its environments."""

    def __init__(self, config, state):
        self.config, self.state = config, state


EVADERS = {RandomEvader.name: RandomEvader, FleeEvader.name: FleeEvader, LearnedEvader.name: LearnedEvader}


def check_evader(name: str) -> str:
    """The name, or ValueError: one of EVADERS, or "learned:PATH" (a learned evader's graph)."""
    if name not in EVADERS and not name.startswith(LearnedEvader.name + ":"):
        raise ValueError(f"unknown evader {name!r}; choose from {sorted(EVADERS)} or 'learned:PATH'")
    return name


def learned_evader_graph(name: str) -> Path | None:
    """The graph file a learned evader's name stands for ("learned": the shipped one); None for the others."""
    kind, _, path = check_evader(name).partition(":")
    return Path(path) if path else SHIPPED_EVADER if kind == LearnedEvader.name else None


def make_evader(name: str):
    """An evader policy by name: "random", "heuristic", "learned" (the shipped graph) or "learned:PATH"."""
    kind, _, path = check_evader(name).partition(":")
    return LearnedEvader(path) if path else EVADERS[kind]()

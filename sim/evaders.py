"""Evader policies behind one interface.

An evader policy has `reset(batch_size, seeds, config)` at the start of episodes and
`act(world) -> actions (B, 2)` in [−α, α]² each control step, reading the robots'
poses from `world.state` (what the overhead tracker also provides). The learned
(DDPG) evader of the paper plugs in behind the same interface.
"""

from __future__ import annotations

import numpy as np

from .motion import ACTION_BOUND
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
        dirs = np.stack([np.cos(self.angles), np.sin(self.angles)], axis=-1)  # (K, 2)
        # Predicted evader positions (B, T, K, 2) for every look-ahead time and heading.
        tau = self.lookahead[None, :, None, None]
        future = np.clip(e_pos[:, None, None, :] + v_e * tau * dirs[None, None], -limit, limit)
        # Pursuers close straight in on each predicted position: (B, T, K, N).
        gap = np.linalg.norm(future[:, :, :, None, :] - p_pos[:, None, None, :, :], axis=-1)
        gap = np.maximum(gap - v_p * self.lookahead[None, :, None, None], 0.0)
        score = gap.min(axis=-1).mean(axis=1)  # (B, K)
        wall_gap = limit - np.abs(future[:, -1]).max(axis=-1)  # (B, K)
        score -= self.wall_weight * np.maximum(self.wall_margin - wall_gap, 0.0)
        turn = np.abs(np.angle(np.exp(1j * (self.angles[None] - e_head[:, None]))))
        score -= self.turn_weight * turn
        best = self.angles[np.argmax(score, axis=1)]
        return steer(e_head, best)

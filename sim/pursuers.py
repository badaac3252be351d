"""Non-learning pursuers: the floor a learned policy must beat.

Both act from the pursuers' own observations (sim/observation.py) only — what each
robot would have at run time — and return actions (B, N, 2).
"""

from __future__ import annotations

import numpy as np

from .observation import EVADER_SLICE, SELF_SLICE, WORLD_V1, teammate_block
from .steering import steer


def _split(obs: np.ndarray):
    s, g = obs[..., SELF_SLICE], obs[..., EVADER_SLICE]
    heading = np.arctan2(s[..., 3], s[..., 2])
    return s, g, heading


class PurePursuit:
    """Head straight for the evader's current position at full speed."""

    name = "pure_pursuit"
    observation = WORLD_V1

    def act(self, obs: np.ndarray) -> np.ndarray:
        _, g, heading = _split(obs)
        return steer(heading, np.arctan2(g[..., 1], g[..., 0]))


class Intercept:
    """Lead the evader to an interception point, and flank when there are teammates.

    Interception: assume the evader keeps its velocity and solve ‖r + v_e t‖ = v_p t
    for the earliest t (capped at `max_lead` s); aim at r + v_e t. Flanking: each
    pursuer looks at the line from the team's centroid to the evader and shifts its
    aim point sideways, on its own side of that line, by `flank` × the distance (at
    most `max_flank` m), so that the team closes from two sides instead of trailing
    in a line. The shift fades as the pursuer gets close.
    """

    name = "intercept"
    observation = WORLD_V1

    def __init__(self, pursuer_speed: float = 0.2, max_lead: float = 6.0, flank: float = 0.35,
                 max_flank: float = 0.6):
        self.pursuer_speed = pursuer_speed
        self.max_lead = max_lead
        self.flank = flank
        self.max_flank = max_flank

    def act(self, obs: np.ndarray) -> np.ndarray:
        _, g, heading = _split(obs)
        rel, dist, v_e = g[..., 0:2], g[..., 2], g[..., 3:5]
        # Earliest t ≥ 0 with ‖rel + v_e t‖ = v_p t  (quadratic a t² + b t + c = 0).
        a = np.sum(v_e * v_e, axis=-1) - self.pursuer_speed**2
        b = 2.0 * np.sum(rel * v_e, axis=-1)
        c = np.sum(rel * rel, axis=-1)
        disc = b * b - 4.0 * a * c
        with np.errstate(divide="ignore", invalid="ignore"):
            roots = np.stack([(-b - np.sqrt(disc)) / (2 * a), (-b + np.sqrt(disc)) / (2 * a)], axis=-1)
        roots = np.where((roots > 0) & np.isfinite(roots), roots, np.inf).min(axis=-1)
        lead = np.where(np.isfinite(roots), np.minimum(roots, self.max_lead), self.max_lead)
        aim = rel + v_e * lead[..., None]
        mates = teammate_block(obs)[..., 0:2]  # teammates relative to me (..., N−1, 2)
        if mates.shape[-2] > 0:
            centroid = mates.sum(axis=-2) / (mates.shape[-2] + 1)  # team centroid relative to me
            axis = rel - centroid
            axis_len = np.linalg.norm(axis, axis=-1, keepdims=True)
            unit = axis / np.maximum(axis_len, 1e-9)
            perp = np.stack([-unit[..., 1], unit[..., 0]], axis=-1)
            side = np.sign(np.sum(-centroid * perp, axis=-1, keepdims=True))  # my side of the line
            side = np.where(side == 0, 1.0, side)
            shift = np.minimum(self.flank * dist, self.max_flank)[..., None]
            aim = aim + side * shift * perp
        return steer(heading, np.arctan2(aim[..., 1], aim[..., 0]))

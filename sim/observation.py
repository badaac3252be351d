"""Pursuer observations o = [s, g, p] (paper, Method: Mamba Policy).

Every feature comes from what the overhead tracker delivers per robot — position,
heading and velocity estimates in the pool frame — and nothing the simulator alone
knows. For pursuer i of N, the flat observation is

    s  (self, 6):     x, y, cos θ, sin θ, vx, vy
    g  (evader, 9):   ex − x, ey − y, ‖e − x‖, vex, vey, ex, ey, cos θe, sin θe
    p  (N − 1 × 4):   for every other pursuer j in ascending index order:
                      xj − x, yj − y, vxj − vx, vyj − vy

so its length is 15 + 4 (N − 1). The policy splits it into N + 1 tokens (self,
evader, one per other pursuer), which is what lets one network serve 2–6 pursuers.
Units are SI (m, m/s); the policy scales them itself.
"""

from __future__ import annotations

import numpy as np

SELF_FIELDS = ("x", "y", "cos_heading", "sin_heading", "vx", "vy")
EVADER_FIELDS = ("evader_dx", "evader_dy", "evader_distance", "evader_vx", "evader_vy",
                 "evader_x", "evader_y", "evader_cos_heading", "evader_sin_heading")
TEAMMATE_FIELDS = ("teammate_dx", "teammate_dy", "teammate_dvx", "teammate_dvy")

SELF_DIM = len(SELF_FIELDS)
EVADER_DIM = len(EVADER_FIELDS)
TEAMMATE_DIM = len(TEAMMATE_FIELDS)
SELF_SLICE = slice(0, SELF_DIM)
EVADER_SLICE = slice(SELF_DIM, SELF_DIM + EVADER_DIM)
TEAMMATES_START = SELF_DIM + EVADER_DIM


def observation_dim(n_pursuers: int) -> int:
    """Length of one pursuer's flat observation for a team of n_pursuers."""
    return TEAMMATES_START + TEAMMATE_DIM * (n_pursuers - 1)


def observation_fields(n_pursuers: int) -> list[str]:
    """Field names of the flat observation, in order (written into the model card)."""
    fields = list(SELF_FIELDS) + list(EVADER_FIELDS)
    for k in range(n_pursuers - 1):
        fields += [f"{name}[{k}]" for name in TEAMMATE_FIELDS]
    return fields


def pursuer_observations(pos: np.ndarray, vel: np.ndarray, heading: np.ndarray, n_pursuers: int) -> np.ndarray:
    """Observations of every pursuer, shape (B, N, 15 + 4(N−1)).

    pos (B, N+1, 2), vel (B, N+1, 2), heading (B, N+1): pursuers first, the evader last.
    """
    n = n_pursuers
    p_pos, p_vel, p_head = pos[:, :n], vel[:, :n], heading[:, :n]
    e_pos, e_vel, e_head = pos[:, n], vel[:, n], heading[:, n]
    batch = pos.shape[0]
    obs = np.empty((batch, n, observation_dim(n)), dtype=np.float64)
    obs[..., 0:2] = p_pos
    obs[..., 2] = np.cos(p_head)
    obs[..., 3] = np.sin(p_head)
    obs[..., 4:6] = p_vel
    rel = e_pos[:, None, :] - p_pos
    obs[..., 6:8] = rel
    obs[..., 8] = np.linalg.norm(rel, axis=-1)
    obs[..., 9:11] = e_vel[:, None, :]
    obs[..., 11:13] = e_pos[:, None, :]
    obs[..., 13] = np.cos(e_head)[:, None]
    obs[..., 14] = np.sin(e_head)[:, None]
    for i in range(n):
        others = [j for j in range(n) if j != i]
        block = obs[:, i, TEAMMATES_START:].reshape(batch, n - 1, TEAMMATE_DIM)
        block[..., 0:2] = p_pos[:, others] - p_pos[:, i : i + 1]
        block[..., 2:4] = p_vel[:, others] - p_vel[:, i : i + 1]
    return obs


def teammate_block(obs: np.ndarray) -> np.ndarray:
    """The teammates part of observations (..., D) as (..., N − 1, 4)."""
    tail = obs[..., TEAMMATES_START:]
    return tail.reshape(*obs.shape[:-1], tail.shape[-1] // TEAMMATE_DIM, TEAMMATE_DIM)

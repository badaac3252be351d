"""Per-pursuer reward r^i = r_cap + r_aux + r_safe (+ r_enc, not in the paper) (paper, Reward Design).

    r_cap  = 12 when the capture happens (to the capturer, or to the whole team)
    r_aux  = −0.35 · ‖x_i − x_e‖          (distance_reward "own", the paper's)
             −0.35 · min_j ‖x_j − x_e‖    ("nearest": the team's closest pursuer, to every pursuer)
             (with a lead of λ s, x_e is the evader's point ahead x_e + λ v_e, held inside the pool)
    r_enc  = −w_enc · ‖(1/N) Σ_j u_j‖,  u_j = (x_j − x_e) / ‖x_j − x_e‖   (encirclement; w_enc = 0: off)
    r_safe = −{ 0                          |d_i| < 1.85 m
              { 80 (|d_i| − 1.85)          1.85 m ≤ |d_i| < 2 m
              { min(e^(2|d_i| − 4), 12)    |d_i| ≥ 2 m

The paper calls r_safe a penalty on boundary-violating behaviour and calls |d_i| "the
distance between agent i and the map boundary", yet its thresholds (zero below 1.85 m,
growing towards 2 m, the wall of a 4 m pool) only make sense for the distance from the
pool centre measured towards the wall. We read |d_i| as that: by default the Chebyshev
distance max(|x|, |y|) (so every wall of the square pool is at |d_i| = 2), optionally the
Euclidean ‖x_i‖ ("euclidean"). The 1.85 m and 2 m thresholds are expressed as
half_size − 0.15 and half_size so that a differently sized pool keeps the same margin.
The term enters the reward with a minus sign. Note the paper's piecewise form drops from
12 to 1 at |d_i| = 2; we keep it as written (robots are held inside the pool, so
|d_i| ≥ 2 happens only in contact with a wall).

"nearest" is not in the paper (and measured worse, docs/results.md): with each pursuer charged
its own distance, a teammate that holds back to cut the evader off pays for it.

r_enc and the lead point are not in the paper either (both off by default). r_enc, the same
for every pursuer of a team, is 0 when the pursuers' bearings seen from the evader cancel (two
on opposite sides: a pincer) and −w_enc when they all come from one side; the lead point
charges a trailing pursuer for where the evader is going. Both answer how the from-scratch
policy fails against the learned evader, which circles the pool near the walls with both
pursuers trailing it (docs/results.md).
"""

from __future__ import annotations

import numpy as np

CAPTURE_REWARD = 12.0
DISTANCE_WEIGHT = 0.35
SAFE_MARGIN = 0.15  # m: 2 − 1.85
SAFE_SLOPE = 80.0
SAFE_CAP = 12.0


def boundary_distance(pos: np.ndarray, metric: str = "chebyshev") -> np.ndarray:
    """|d_i|: the distance from the pool centre towards the wall, pos (..., 2) → (...)."""
    if metric == "chebyshev":
        return np.max(np.abs(pos), axis=-1)
    if metric == "euclidean":
        return np.linalg.norm(pos, axis=-1)
    raise ValueError(f"unknown boundary metric {metric!r}; use 'chebyshev' or 'euclidean'")


def safety_penalty(d: np.ndarray, half_size: float = 2.0) -> np.ndarray:
    """The paper's r_safe magnitude for |d_i| = d (returned ≥ 0; the reward subtracts it)."""
    inner = half_size - SAFE_MARGIN
    ramp = SAFE_SLOPE * (d - inner)
    outside = np.minimum(np.exp(2.0 * d - 2.0 * half_size), SAFE_CAP)
    return np.where(d < inner, 0.0, np.where(d < half_size, ramp, outside))


def pursuer_rewards(pursuer_pos: np.ndarray, evader_pos: np.ndarray, capture_credit: np.ndarray,
                    half_size: float = 2.0, metric: str = "chebyshev",
                    boundary_weight: float = 1.0, distance_reward: str = "own",
                    encirclement_weight: float = 0.0, distance_target: np.ndarray | None = None
                    ) -> dict[str, np.ndarray]:
    """Reward terms for pursuers (B, N, 2) chasing evaders (B, 2).

    capture_credit (B, N): 1 for a pursuer credited with a capture this step, else 0;
    boundary_weight scales r_safe (1: the paper's; 0: off); distance_reward "own" or "nearest" (above);
    encirclement_weight is w_enc of r_enc (0: off, the paper's reward); distance_target (B, 2): the
    point r_aux measures to instead of the evader (its lead point; None: the evader).
    Returns the terms and their sum, each (B, N).
    """
    offset = pursuer_pos - evader_pos[:, None, :]
    bearings = offset / np.maximum(np.linalg.norm(offset, axis=-1), 1e-9)[..., None]
    alignment = np.linalg.norm(bearings.mean(axis=1), axis=-1)  # ‖(1/N) Σ_j u_j‖ ∈ [0, 1]
    target = evader_pos if distance_target is None else distance_target
    distance = np.linalg.norm(pursuer_pos - target[:, None, :], axis=-1)
    if distance_reward == "nearest":
        distance = np.broadcast_to(distance.min(axis=1, keepdims=True), distance.shape)
    elif distance_reward != "own":
        raise ValueError(f"distance_reward must be 'own' or 'nearest', got {distance_reward!r}")
    r_cap = CAPTURE_REWARD * capture_credit
    r_aux = -DISTANCE_WEIGHT * distance
    r_safe = -boundary_weight * safety_penalty(boundary_distance(pursuer_pos, metric), half_size)
    r_enc = np.broadcast_to(-encirclement_weight * alignment[:, None], distance.shape)
    return {"capture": r_cap, "distance": r_aux, "safety": r_safe, "encirclement": r_enc,
            "total": r_cap + r_aux + r_safe + r_enc}

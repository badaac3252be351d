"""Pursuer observations o = [s, g, p] (paper, Method: Mamba Policy), in named layouts.

Every feature comes from what the overhead tracker delivers per robot — position,
heading and velocity estimates in the pool frame — and nothing the simulator alone
knows. For pursuer i of N the flat observation is s (6), g (9), then p (4) for every
other pursuer j in ascending index order, so its length is 15 + 4 (N − 1) in every
layout. The policy splits it into N + 1 tokens (self, evader, one per other pursuer),
which is what lets one network serve 2–6 pursuers. Units are SI (m, m/s); the policy
scales them itself. A policy names the layout it was trained on (its config and model
card); the world, the evaluation and the runtime build that layout.

"world-v1" — the pool frame (the paper's reading; the shipped planner-clone policy):

    s  x, y, cos θ, sin θ, vx, vy
    g  ex − x, ey − y, ‖e − x‖, vex, vey, ex, ey, cos θe, sin θe
    p  xj − x, yj − y, vxj − vx, vyj − vy

"ego-v2" — what the pursuer needs to steer, in its own body frame (forward along its
heading θ, left 90° anticlockwise of it): every relative vector u becomes R(−θ) u =
(u_x cos θ + u_y sin θ, −u_x sin θ + u_y cos θ); its own pose stays in the pool frame
(the walls are there):

    s  x, y, cos θ, sin θ, v_forward, v_left                       (own velocity, body frame)
    g  e_forward, e_left, ‖e − x‖, ve_forward, ve_left, ex, ey,   (evader offset and velocity,
       cos(θe − θ), sin(θe − θ)                                    body frame; its heading relative)
    p  j_forward, j_left, dv_forward, dv_left                      (teammate offset, velocity difference)
"""

from __future__ import annotations

from typing import Literal

import numpy as np

WORLD_V1, EGO_V2 = "world-v1", "ego-v2"
DEFAULT_LAYOUT = WORLD_V1
LAYOUT_FIELDS = {
    WORLD_V1: (("x", "y", "cos_heading", "sin_heading", "vx", "vy"),
               ("evader_dx", "evader_dy", "evader_distance", "evader_vx", "evader_vy",
                "evader_x", "evader_y", "evader_cos_heading", "evader_sin_heading"),
               ("teammate_dx", "teammate_dy", "teammate_dvx", "teammate_dvy")),
    EGO_V2: (("x", "y", "cos_heading", "sin_heading", "v_forward", "v_left"),
             ("evader_forward", "evader_left", "evader_distance", "evader_v_forward", "evader_v_left",
              "evader_x", "evader_y", "evader_cos_relative_heading", "evader_sin_relative_heading"),
             ("teammate_forward", "teammate_left", "teammate_dv_forward", "teammate_dv_left")),
}
LAYOUTS = tuple(LAYOUT_FIELDS)
Layout = Literal[WORLD_V1, EGO_V2]  # a config field naming a layout (sharkswarm/fields.py)
SELF_FIELDS, EVADER_FIELDS, TEAMMATE_FIELDS = LAYOUT_FIELDS[DEFAULT_LAYOUT]

SELF_DIM = len(SELF_FIELDS)
EVADER_DIM = len(EVADER_FIELDS)
TEAMMATE_DIM = len(TEAMMATE_FIELDS)
SELF_SLICE = slice(0, SELF_DIM)
EVADER_SLICE = slice(SELF_DIM, SELF_DIM + EVADER_DIM)
TEAMMATES_START = SELF_DIM + EVADER_DIM


def check_layout(layout: str) -> str:
    """The layout name, or ValueError naming the known ones."""
    if layout not in LAYOUT_FIELDS:
        raise ValueError(f"unknown observation layout {layout!r}; known: {list(LAYOUTS)}")
    return layout


def observation_dim(n_pursuers: int) -> int:
    """Length of one pursuer's flat observation for a team of n_pursuers (every layout)."""
    return TEAMMATES_START + TEAMMATE_DIM * (n_pursuers - 1)


def observation_fields(n_pursuers: int, layout: str = DEFAULT_LAYOUT) -> list[str]:
    """Field names of the flat observation, in order (written into the model card)."""
    own, evader, mate = LAYOUT_FIELDS[check_layout(layout)]
    fields = list(own) + list(evader)
    for k in range(n_pursuers - 1):
        fields += [f"{name}[{k}]" for name in mate]
    return fields


def _body_frame(u: np.ndarray, cos: np.ndarray, sin: np.ndarray) -> np.ndarray:
    """R(−θ) u for vectors u (..., 2) and cos θ, sin θ broadcastable to u[..., 0]."""
    return np.stack([u[..., 0] * cos + u[..., 1] * sin, -u[..., 0] * sin + u[..., 1] * cos], axis=-1)


def pursuer_observations(pos: np.ndarray, vel: np.ndarray, heading: np.ndarray, n_pursuers: int,
                         layout: str = DEFAULT_LAYOUT) -> np.ndarray:
    """Observations of every pursuer in `layout`, shape (B, N, 15 + 4(N−1)).

    pos (B, N+1, 2), vel (B, N+1, 2), heading (B, N+1): pursuers first, the evader last.
    """
    ego = check_layout(layout) == EGO_V2
    n = n_pursuers
    p_pos, p_vel, p_head = pos[:, :n], vel[:, :n], heading[:, :n]
    e_pos, e_vel, e_head = pos[:, n], vel[:, n], heading[:, n]
    batch = pos.shape[0]
    cos, sin = np.cos(p_head), np.sin(p_head)

    def frame(u):  # (B, N, 2) relative vectors in the layout's frame
        return _body_frame(u, cos, sin) if ego else u

    obs = np.empty((batch, n, observation_dim(n)), dtype=np.float64)
    obs[..., 0:2] = p_pos
    obs[..., 2] = cos
    obs[..., 3] = sin
    obs[..., 4:6] = frame(p_vel)
    rel = e_pos[:, None, :] - p_pos
    obs[..., 6:8] = frame(rel)
    obs[..., 8] = np.linalg.norm(rel, axis=-1)
    obs[..., 9:11] = frame(np.broadcast_to(e_vel[:, None, :], p_vel.shape))
    obs[..., 11:13] = e_pos[:, None, :]
    e_rel_head = e_head[:, None] - p_head if ego else np.broadcast_to(e_head[:, None], p_head.shape)
    obs[..., 13] = np.cos(e_rel_head)
    obs[..., 14] = np.sin(e_rel_head)
    for i in range(n):
        others = [j for j in range(n) if j != i]
        block = obs[:, i, TEAMMATES_START:].reshape(batch, n - 1, TEAMMATE_DIM)
        offset = p_pos[:, others] - p_pos[:, i : i + 1]
        dvel = p_vel[:, others] - p_vel[:, i : i + 1]
        if ego:
            offset = _body_frame(offset, cos[:, i : i + 1], sin[:, i : i + 1])
            dvel = _body_frame(dvel, cos[:, i : i + 1], sin[:, i : i + 1])
        block[..., 0:2] = offset
        block[..., 2:4] = dvel
    return obs


def teammate_block(obs: np.ndarray) -> np.ndarray:
    """The teammates part of observations (..., D) as (..., N − 1, 4)."""
    tail = obs[..., TEAMMATES_START:]
    return tail.reshape(*obs.shape[:-1], tail.shape[-1] // TEAMMATE_DIM, TEAMMATE_DIM)


# ---- the evader's own observation (the learned evader, models/ddpg_evader.py) -------------
EVADER_LAYOUT = "evader-v1"
EVADER_OBS_FIELDS = (("x", "y", "cos_heading", "sin_heading", "v_forward", "v_left")
                     + tuple(f"{name}[{k}]" for k in range(2) for name in
                             ("pursuer_forward", "pursuer_left", "pursuer_distance", "pursuer_v_forward",
                              "pursuer_v_left"))
                     + ("centroid_forward", "centroid_left"))
EVADER_OBS_DIM = len(EVADER_OBS_FIELDS)


def evader_observations(pos: np.ndarray, vel: np.ndarray, heading: np.ndarray, n_pursuers: int) -> np.ndarray:
    """The evader's observation "evader-v1", shape (B, 18), for any team of 2–6 pursuers.

    In the evader's body frame (as "ego-v2" above): its own pose in the pool frame and its
    velocity; the two nearest pursuers, nearest first — offset, distance, velocity; the
    offset of the pursuers' centroid. Same inputs as pursuer_observations.
    """
    n = n_pursuers
    e_pos, e_vel, e_head = pos[:, n], vel[:, n], heading[:, n]
    cos, sin = np.cos(e_head)[:, None], np.sin(e_head)[:, None]
    offset = pos[:, :n] - e_pos[:, None]
    distance = np.linalg.norm(offset, axis=-1)
    nearest = np.argsort(distance, axis=1, kind="stable")[:, :2]
    take = np.take_along_axis
    near_offset = _body_frame(take(offset, nearest[..., None], 1), cos, sin)
    near_vel = _body_frame(take(vel[:, :n], nearest[..., None], 1), cos, sin)
    near = np.concatenate([near_offset, take(distance, nearest, 1)[..., None], near_vel], axis=-1)
    return np.concatenate([e_pos, cos, sin, _body_frame(e_vel, cos[:, 0], sin[:, 0]), near.reshape(-1, 10),
                           _body_frame(offset.mean(axis=1), cos[:, 0], sin[:, 0])], axis=-1)

"""Robot-shark motion model driven by CPG commands (tail-beat frequency ω, offset b).

The robot sharks swim with a central pattern generator: the tail beats at frequency
ω (Hz) around an offset angle b (rad). Thrust grows with ω, a non-zero offset turns
the fish. Per robot, with forward speed v and yaw rate r:

    v* = min(k_v · ω, v_max)                  steady-state speed for the command
    r* = clip(k_r · b, −r_max, r_max)          steady-state yaw rate for the command
    dv/dt = (v* − v) / τ_v                    first-order speed lag
    dr/dt = (r* − r) / τ_r                    first-order yaw-rate lag
    dθ/dt = r,  dx/dt = v cos θ,  dy/dt = v sin θ

The lags are integrated exactly for a command held over a sub-step h
(v ← v* + (v − v*)·e^(−h/τ)), so any sub-step is stable; the sub-step only sets the
position/capture resolution. Walls: a robot's centre is held inside the pool
(|x|, |y| ≤ half size − body radius); the velocity component into a wall is lost.
With contact on (WorldConfig.contact), robots are discs of their hull's beam (`body_width`)
that cannot overlap: after each sub-step, touching robots are pushed apart along their line
of centres, and, as at a wall, the velocity into the other robot is lost (`separate_bodies`).
Optional process noise adds Gaussian perturbations to v and r each sub-step.

A policy action a = (a_ω, a_b) ∈ [−α, α]² maps affinely onto the command:
    ω = ω_max · (a_ω + α) / (2α)        (a_ω = −α: tail at rest, +α: full beat)
    b = b_max · a_b / α
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np

from .. import fields
from ..fields import NonNegativeFloat, PositiveFloat, Range, from_table

ACTION_BOUND = 2.0  # α of the paper's action head


@dataclass(frozen=True)
class MotionProfile:
    """Motion parameters of one robot shark (SI units; calibration can fit them)."""

    max_speed: Annotated[float, Range(gt=0, le=5.0, why="a robot shark")] = 0.2  # m/s, v_max
    speed_gain: PositiveFloat = 0.12  # m/s per Hz of tail beat, k_v
    speed_tau: PositiveFloat = 0.5  # s, τ_v
    max_frequency: PositiveFloat = 2.0  # Hz, ω_max
    max_offset: PositiveFloat = 0.5  # rad, b_max
    yaw_gain: PositiveFloat = 1.6  # rad/s per rad of offset, k_r
    max_yaw_rate: PositiveFloat = 0.8  # rad/s, r_max (turn-rate limit)
    yaw_tau: PositiveFloat = 0.25  # s, τ_r
    body_radius: NonNegativeFloat = 0.0  # m, how far the centre stays from a wall
    # m, the hull's beam: with contact on, a disc of this diameter no other robot enters. 0.2 m: the robot
    # sharks are 0.68 m long (the paper, "Robot Shark") and 0.2 m wide as the mock camera draws them
    # (hil/camera.py); the beam, not the length, so that contact (0.2 m apart) comes after capture (R_c)
    body_width: NonNegativeFloat = 0.2
    speed_noise: NonNegativeFloat = 0.0  # m/s per √s, process noise on v
    yaw_noise: NonNegativeFloat = 0.0  # rad/s per √s, process noise on r

    def __post_init__(self) -> None:
        fields.check(self, "motion profile")

    @classmethod
    def from_dict(cls, data: dict) -> "MotionProfile":
        return from_table(cls, data, "motion profile")

    @classmethod
    def from_toml(cls, path: str | Path) -> "MotionProfile":
        """Load a profile from a TOML file (a table of the fields above, or a [profile] table)."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"motion profile file not found: {path}")
        data = tomllib.loads(path.read_text())
        return cls.from_dict(data.get("profile", data))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


PURSUER_PROFILE = MotionProfile()
EVADER_PROFILE = MotionProfile(max_speed=0.3, speed_gain=0.18)


@dataclass(frozen=True)
class ProfileArrays:
    """Profiles of the robots of a world stacked as arrays of shape (R,)."""

    max_speed: np.ndarray
    speed_gain: np.ndarray
    speed_tau: np.ndarray
    max_frequency: np.ndarray
    max_offset: np.ndarray
    yaw_gain: np.ndarray
    max_yaw_rate: np.ndarray
    yaw_tau: np.ndarray
    body_radius: np.ndarray
    body_width: np.ndarray
    speed_noise: np.ndarray
    yaw_noise: np.ndarray

    @classmethod
    def stack(cls, profiles: list[MotionProfile], batch_size: int | None = None) -> "ProfileArrays":
        """Stack per-robot profiles; with batch_size, as contiguous (B, R) arrays.

        Full (B, R) arrays let numpy run the batched maths as flat loops (broadcasting an
        (R,) array over a short robot axis is several times slower).
        """
        arrays = {f.name: np.array([getattr(p, f.name) for p in profiles], dtype=np.float64)
                  for f in dataclasses.fields(cls)}
        if batch_size is not None:
            arrays = {k: np.ascontiguousarray(np.broadcast_to(v, (batch_size, v.size))) for k, v in arrays.items()}
        return cls(**arrays)


def action_to_command(action: np.ndarray, max_frequency, max_offset, alpha: float = ACTION_BOUND) -> np.ndarray:
    """Map policy actions (..., 2) in [−α, α]² to CPG commands (..., 2) = (ω Hz, b rad)."""
    a = np.clip(np.asarray(action, dtype=np.float64), -alpha, alpha)
    omega = np.asarray(max_frequency) * (a[..., 0] + alpha) / (2.0 * alpha)
    offset = np.asarray(max_offset) * a[..., 1] / alpha
    return np.stack([omega, offset], axis=-1)


def command_to_action(command: np.ndarray, max_frequency, max_offset, alpha: float = ACTION_BOUND) -> np.ndarray:
    """Inverse of action_to_command (commands outside the profile's range are clipped)."""
    c = np.asarray(command, dtype=np.float64)
    a_omega = 2.0 * alpha * c[..., 0] / np.asarray(max_frequency) - alpha
    a_offset = alpha * c[..., 1] / np.asarray(max_offset)
    return np.clip(np.stack([a_omega, a_offset], axis=-1), -alpha, alpha)


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Wrap radians to (−π, π]."""
    wrapped = np.mod(np.asarray(angle) + np.pi, 2.0 * np.pi) - np.pi
    return np.where(wrapped == -np.pi, np.pi, wrapped)


def command_targets(command: np.ndarray, prof: ProfileArrays) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state speed v* and yaw rate r* (B, R) for CPG commands (B, R, 2) = (ω, b)."""
    omega = np.minimum(np.maximum(command[..., 0], 0.0), prof.max_frequency)
    offset = np.minimum(np.maximum(command[..., 1], -prof.max_offset), prof.max_offset)
    v_target = np.minimum(prof.speed_gain * omega, prof.max_speed)
    r_target = np.minimum(np.maximum(prof.yaw_gain * offset, -prof.max_yaw_rate), prof.max_yaw_rate)
    return v_target, r_target


def lag_decay(prof: ProfileArrays, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-robot decay factors (e^(−h/τ_v), e^(−h/τ_r)) of the lags over a sub-step h."""
    return np.exp(-h / prof.speed_tau), np.exp(-h / prof.yaw_tau)


def integrate_substep(pos, heading, speed, yaw_rate, v_target, r_target, decay, prof: ProfileArrays, h: float,
                      half_size: float, noise: tuple[np.ndarray, np.ndarray] | None = None):
    """Advance every robot by one sub-step h under held command targets (command_targets).

    Arrays: pos (B, R, 2), heading/speed/yaw_rate/v_target/r_target (B, R);
    decay: lag_decay(prof, h). noise: optional standard-normal draws (B, R) for speed
    and yaw rate. Returns (pos, heading, speed, yaw_rate, velocity (B, R, 2)); the
    heading is not wrapped here (callers wrap once after their sub-steps).
    """
    # Exact first-order lag for a command held over h: v ← v* + (v − v*) e^(−h/τ).
    speed = v_target + (speed - v_target) * decay[0]
    yaw_rate = r_target + (yaw_rate - r_target) * decay[1]
    if noise is not None:
        speed = speed + prof.speed_noise * math.sqrt(h) * noise[0]
        yaw_rate = yaw_rate + prof.yaw_noise * math.sqrt(h) * noise[1]
        speed = np.minimum(np.maximum(speed, 0.0), prof.max_speed)
        yaw_rate = np.minimum(np.maximum(yaw_rate, -prof.max_yaw_rate), prof.max_yaw_rate)
    # Translate along the midpoint heading; hold the centre inside the walls.
    mid_heading = heading + 0.5 * h * yaw_rate
    heading = heading + h * yaw_rate
    limit = half_size - prof.body_radius  # (R,) or (B, R), like the profile arrays
    travel = speed * h
    # Direction cosines in float32 (several times faster than float64 trig on a batch); their
    # 6e-8 relative error moves a robot by < 1e-9 m per sub-step.
    mid32 = mid_heading.astype(np.float32)
    new_pos = np.empty_like(pos)
    new_pos[..., 0] = np.minimum(np.maximum(pos[..., 0] + travel * np.cos(mid32), -limit), limit)
    new_pos[..., 1] = np.minimum(np.maximum(pos[..., 1] + travel * np.sin(mid32), -limit), limit)
    velocity = (new_pos - pos) / h
    return new_pos, heading, speed, yaw_rate, velocity


def separate_bodies(pos: np.ndarray, width: np.ndarray, limit: np.ndarray, sweeps: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Robots moved apart so that no two discs of diameter `width` overlap, each pair by half the overlap
    along its line of centres (`sweeps` passes over the pairs), centres held inside the walls.

    pos (B, R, 2); width, limit (B, R) (the profile arrays; limit = half size − body radius). Returns the new
    positions and which pairs touched before (B, R(R−1)/2, in the order of `np.triu_indices(R, 1)`).
    """
    first, second = np.triu_indices(pos.shape[1], 1)
    pos = pos.copy()
    touched = None
    for _ in range(sweeps):
        touching = np.zeros((pos.shape[0], first.size), dtype=bool)
        for k, (i, j) in enumerate(zip(first, second)):
            offset = pos[:, j] - pos[:, i]
            dist = np.sqrt(offset[:, 0] ** 2 + offset[:, 1] ** 2)
            reach = 0.5 * (width[:, i] + width[:, j])
            overlap = reach - dist
            touching[:, k] = overlap > 0
            if not touching[:, k].any():
                continue
            # Coincident centres part along x (any direction would do; this one is deterministic).
            unit = np.where((dist > 1e-12)[:, None], offset / np.maximum(dist, 1e-12)[:, None], [1.0, 0.0])
            push = 0.5 * np.maximum(overlap, 0.0)[:, None] * unit
            pos[:, i] -= push
            pos[:, j] += push
        touched = touching if touched is None else touched
        np.clip(pos, -limit[..., None], limit[..., None], out=pos)
    return pos, touched

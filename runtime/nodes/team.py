"""The team of a run in world order (pursuers first, the evader last) and poses from tracks.

`Team` is the one description of the robots and their world (`WorldConfig`: pool size, capture
radius, control period) that every node reads; it is built from the pool config once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sharkswarm.comms import schemas
from sharkswarm.sim.motion import MotionProfile
from sharkswarm.sim.world import WorldConfig

from ..config import RuntimeConfig


@dataclass(frozen=True)
class Team:
    """Robot ids in world order and the simulated world they correspond to."""

    ids: tuple[int, ...]  # pursuers first, the evader last
    profiles: tuple[MotionProfile, ...]
    world: WorldConfig  # n_pursuers, pool size, capture radius, dt, profiles: what every node reads them from
    addresses: tuple[int, ...]  # RF addresses, in the order of ids

    @property
    def n_pursuers(self) -> int:
        return len(self.ids) - 1

    @property
    def pursuer_ids(self) -> tuple[int, ...]:
        return self.ids[:-1]

    @property
    def evader_id(self) -> int:
        return self.ids[-1]

    def index(self, robot_id: int) -> int:
        return self.ids.index(robot_id)

    def profile(self, robot_id: int) -> MotionProfile:
        return self.profiles[self.index(robot_id)]

    @classmethod
    def from_config(cls, config: RuntimeConfig, dt: float) -> "Team":
        robots = config.team
        profiles = tuple(r.motion_profile(config.base_dir) for r in robots)
        horizon = max(1, round(config.pool.horizon_s / dt))
        world = WorldConfig(n_pursuers=len(robots) - 1, half_size=config.pool.half_size, dt=dt, horizon=horizon,
                            capture_radius=config.pool.capture_radius, pursuer_profile=profiles[0],
                            evader_profile=profiles[-1], contact=config.pool.contact)
        return cls(tuple(r.id for r in robots), profiles, world, tuple(r.address for r in robots))


def team_arrays(tracks: schemas.Tracks, team: Team):
    """(pos (1, R, 2), vel (1, R, 2), heading (1, R)) in world order, or None if a robot is missing."""
    by_id = {p.robot_id: p for p in tracks.robots}
    if any(i not in by_id for i in team.ids):
        return None
    poses = [by_id[i] for i in team.ids]
    pos = np.array([[[p.x, p.y] for p in poses]], dtype=np.float64)
    vel = np.array([[[p.vx, p.vy] for p in poses]], dtype=np.float64)
    heading = np.array([[p.heading for p in poses]], dtype=np.float64)
    return pos, vel, heading


def nearest_pursuer(tracks: schemas.Tracks, team: Team) -> tuple[int, float] | None:
    """(pursuer id, distance m) of the pursuer closest to the evader in these tracks; None without both."""
    by_id = {p.robot_id: p for p in tracks.robots}
    e = by_id.get(team.evader_id)
    gaps = [(i, float(np.hypot(by_id[i].x - e.x, by_id[i].y - e.y))) for i in team.pursuer_ids
            if e is not None and i in by_id]
    return min(gaps, key=lambda g: g[1]) if gaps else None

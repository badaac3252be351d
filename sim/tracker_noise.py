"""The pursuers' observations as the overhead tracker would deliver them (off unless WorldConfig.tracker is set).

Each control step the tracker measures every robot: its position with Gaussian noise of
`position_std` per axis, its heading with `heading_std`; with probability `dropout` a robot is
not seen, and its last track is held (position, heading and velocity). Velocity is the finite
difference of the measured positions over the time between the two sightings. The pursuers'
observation shows the tracks `latency_steps` control steps late. The defaults are what the mock
hardware-in-the-loop pool measures (`python benchmarks/measure_tracker.py`, docs/evaluation.md).
Randomness comes from one stream per environment (sim/rng.py), seeded from the episode's seed.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass

import numpy as np

from .. import fields
from ..fields import Fraction, NonNegativeFloat, NonNegativeInt
from .motion import wrap_angle
from .rng import BatchRng


@dataclass(frozen=True)
class TrackerNoise:
    """How the tracker degrades the pursuers' observations (module docstring); SI units."""

    # Defaults: the mock pool's published tracks against the simulator's poses (10 episodes, 2 pursuers,
    # 8880 robot-frames; docs/evaluation.md): 0.42 mm, 0.0103 rad, no frame unmeasured, lag 0 frames.
    position_std: NonNegativeFloat = 0.00042  # m per axis
    heading_std: NonNegativeFloat = 0.0103  # rad
    dropout: Fraction = 0.0  # per robot and control step: the robot unseen, its track held
    latency_steps: NonNegativeInt = 0  # control steps between a pose and the observation that shows it

    def __post_init__(self) -> None:
        fields.check(self, "tracker noise")

    def scaled(self, factor: float) -> "TrackerNoise":
        """This profile with its noise and dropout rate times `factor` (the latency unchanged)."""
        if not (np.isfinite(factor) and factor > 0):
            raise ValueError(f"tracker_noise: the scale must be a number > 0, got {factor!r}")
        return dataclasses.replace(self, position_std=self.position_std * factor,
                                   heading_std=self.heading_std * factor, dropout=self.dropout * factor)


MOCK_HIL = TrackerNoise()  # the measured profile


class TrackedPoses:
    """Tracks of B environments' robots, measured once per control step (TrackerNoise)."""

    def __init__(self, noise: TrackerNoise, seeds: np.ndarray, dt: float):
        self.noise, self.dt = noise, dt
        self.rng = BatchRng(np.asarray(seeds, dtype=np.uint64) ^ np.uint64(0x7EAC4ED0))
        self.pos = self.heading = self.vel = self.age = None
        self.shown: deque = deque(maxlen=noise.latency_steps + 1)

    def _measure(self, pos: np.ndarray, heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r = pos.shape[1]
        return (pos + self.noise.position_std * self.rng.normal(r, 2),
                wrap_angle(heading + self.noise.heading_std * self.rng.normal(r)))

    def reset(self, pos: np.ndarray, heading: np.ndarray) -> None:
        """The first sighting of every robot (at rest: velocity 0)."""
        self.pos, self.heading = self._measure(pos, heading)
        self.vel, self.age = np.zeros_like(pos), np.zeros(heading.shape)
        self.shown.clear()
        self.shown.extend([(self.pos, self.vel, self.heading)] * self.shown.maxlen)

    def reset_envs(self, rows: np.ndarray, seeds: np.ndarray, pos: np.ndarray, heading: np.ndarray) -> None:
        """The first sighting in environments `rows` (their seeds and poses), as a reset of those alone would
        give; the other environments' tracks and the poses still to be shown kept."""
        part = TrackedPoses(self.noise, seeds, self.dt)
        part.reset(pos, heading)
        self.rng.state[rows] = part.rng.state

        def spliced(mine: np.ndarray, theirs: np.ndarray) -> np.ndarray:
            out = mine.copy()
            out[rows] = theirs
            return out

        self.pos, self.heading, self.vel, self.age = (spliced(getattr(self, k), getattr(part, k))
                                                      for k in ("pos", "heading", "vel", "age"))
        self.shown = deque([tuple(spliced(m, t) for m, t in zip(entry, part.shown[0])) for entry in self.shown],
                           maxlen=self.shown.maxlen)

    def update(self, pos: np.ndarray, heading: np.ndarray) -> None:
        """One control step later: a new sighting of every robot not dropped."""
        seen_pos, seen_heading = self._measure(pos, heading)
        dropped = self.rng.uniform(pos.shape[1]) < self.noise.dropout
        vel = (seen_pos - self.pos) / ((self.age + 1.0) * self.dt)[..., None]
        self.pos = np.where(dropped[..., None], self.pos, seen_pos)
        self.heading = np.where(dropped, self.heading, seen_heading)
        self.vel = np.where(dropped[..., None], self.vel, vel)
        self.age = np.where(dropped, self.age + 1.0, 0.0)
        self.shown.append((self.pos, self.vel, self.heading))

    def observed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(pos, vel, heading) as the pursuers' observation shows them now."""
        return self.shown[0]

"""The tracker's logic: camera frames → vision's Tracker → one bus Tracks message per frame.

`Tracker` is the logic (no bus); nodes.TrackerNode puts it on the bus.
"""

from __future__ import annotations

import time

from sharkswarm import vision
from sharkswarm.calibration import Calibration
from sharkswarm.comms import schemas
from sharkswarm.hil.camera import CameraRig, true_calibration
from sharkswarm.vision import LOST, TRACKING, Frame, MarkerConfig, TrackerConfig

from ..config import RuntimeConfig


def marker_config(config: RuntimeConfig) -> MarkerConfig:
    """Robot markers and yaw offsets of the configured robots."""
    return MarkerConfig(robot_of_marker={r.id if r.marker is None else r.marker: r.id for r in config.robots},
                        yaw_offset={r.id: r.yaw_offset for r in config.robots if r.yaw_offset})


def mock_rig(config: RuntimeConfig) -> CameraRig:
    return CameraRig(image_size=(config.camera.width, config.camera.height), half_size=config.pool.half_size)


def load_calibration(config: RuntimeConfig) -> Calibration:
    if config.camera.calibration:
        return Calibration.load(config.path(config.camera.calibration))
    return true_calibration(mock_rig(config))


class Tracker:
    """Frames in time order → Tracks (tracking and coasting robots; `measured` = seen in this frame)."""

    def __init__(self, calibration: Calibration, markers: MarkerConfig, config: TrackerConfig | None = None):
        self.calibration, self.markers, self.config = calibration, markers, config or TrackerConfig()
        self.reset()

    @classmethod
    def from_config(cls, config: RuntimeConfig) -> "Tracker":
        """The configured robots' markers and calibration, and [tracker] (walls: the pool's, unless set)."""
        return cls(load_calibration(config), marker_config(config), config.tracker_config())

    def reset(self) -> None:
        """Forget every track (a new episode: the robots were moved)."""
        self.tracker = vision.Tracker(self.calibration, self.config, self.markers)

    def process(self, frame: Frame) -> schemas.Tracks:
        tracks = self.tracker.update(frame)
        poses = tuple(schemas.RobotPose(t.robot_id, t.x, t.y, t.heading, t.vx, t.vy, t.status == TRACKING)
                      for t in tracks if t.status != LOST)
        return schemas.Tracks(frame.timestamp, frame.index, poses)


def on_the_wire(msg: schemas.Message) -> schemas.Message:
    """`msg` as a subscriber receives it (float32 fields): what replay must compare against."""
    return schemas.decode(schemas.encode(msg))


class Pacer:
    """Holds frames to their camera clock: `delay(timestamp)` is how long to wait before handling the
    frame so that camera time and wall time advance together from the first frame (a recorded video
    plays at its own rate; a live camera's frames are already due)."""

    def __init__(self, clock=time.monotonic):
        self.clock = clock
        self.origin: tuple[float, float] | None = None  # (first timestamp, wall time then)

    def delay(self, timestamp: float) -> float:
        if self.origin is None:
            self.origin = (timestamp, self.clock())
        return max(0.0, self.origin[1] + (timestamp - self.origin[0]) - self.clock())

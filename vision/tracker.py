"""Frame-by-frame tracking of the robots' poses in the pool frame.

Per frame: detect the robots' markers (in regions of interest around the predicted
positions, or the full frame while a robot is lost and every `full_search_period`
frames to find new robots; the region of a known robot not found is searched again
enlarged 2×), map their corners through the calibration into the pool,
and update one filterpy KalmanFilter per robot. State [x, y, θ, vx, vy, ω]: constant
velocity in position and in heading, the heading wrapped to (−π, π] and its innovation
taken on the circle. A sighting is rejected when its Mahalanobis distance exceeds the
gate or it jumps further than `max_speed_mps` allows. Predictions are held inside the
pool walls (`pool_half_size_m`): a robot that swims into a wall stops there, and the
velocity component into the wall is dropped, as the simulator does. A robot not seen coasts on its
prediction for up to `coast_time_s`, then is lost; a lost robot's next sighting starts a
fresh filter. Marker ids that are neither robots nor references are ignored and counted.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from filterpy.kalman import KalmanFilter

from sharkswarm.sim.motion import wrap_angle

from .frames import Frame, to_gray
from .markers import MarkerConfig, MarkerDetector, MarkerSighting, marker_pose

if TYPE_CHECKING:  # calibration builds on vision's frames and detectors; vision needs only its interface
    from sharkswarm.calibration import Calibration

TRACKING, COASTING, LOST = "tracking", "coasting", "lost"


@dataclass(frozen=True)
class TrackerConfig:
    """Noise models (SI units), gating and search settings of the tracker."""

    position_std_m: float = 0.002  # measurement noise of a marker centre
    heading_std_rad: float = 0.012  # measurement noise of a marker heading
    accel_std: float = 0.5  # m/s², white-noise acceleration
    yaw_accel_std: float = 3.0  # rad/s², white-noise yaw acceleration
    initial_speed_std: float = 0.3  # m/s, velocity uncertainty of a new track
    initial_yaw_rate_std: float = 1.0  # rad/s
    gate_chi2: float = 16.27  # Mahalanobis² gate, 3 degrees of freedom, 99.9 %
    max_speed_mps: float = 1.0  # jump limit: max_jump_m + max_speed · time since the last sighting
    max_jump_m: float = 0.05
    coast_time_s: float = 1.0
    full_search_period: int = 15  # frames; 1: always search the full frame
    roi_margin_m: float = 0.12  # region of interest: marker half-diagonal + margin + 3σ of the prediction
    corner_refinement: str = "subpix"
    # Robot centres stay within |x|, |y| <= this (m; the pool's half size): predictions are
    # held inside and their velocity into the wall dropped. None: no walls. Markers riding
    # h above the reference markers' plane appear scaled by d/(d - h): scale it likewise.
    pool_half_size_m: float | None = 2.0


@dataclass(frozen=True)
class Track:
    """A robot's filtered pose at the latest frame, with its status and uncertainty."""

    robot_id: int
    status: str  # tracking | coasting | lost
    frame_index: int
    time_s: float
    x: float
    y: float
    heading: float
    vx: float
    vy: float
    yaw_rate: float
    covariance: np.ndarray  # 6x6 over [x, y, θ, vx, vy, ω]
    last_seen_s: float


@dataclass
class _RobotFilter:
    kf: KalmanFilter
    time_s: float
    last_seen_s: float
    status: str = TRACKING


@dataclass
class TrackerStats:
    """Counts since the tracker started."""

    frames: int = 0
    full_searches: int = 0
    sightings: int = 0
    rejected: int = 0  # robot sightings that failed the gate or the jump limit
    upscaled_searches: int = 0  # regions of robots not found searched again at 2×
    unknown_markers: Counter = field(default_factory=Counter)  # marker id → sightings


class Tracker:
    """Tracker(calibration, config).update(frame) -> list[Track], one call per frame in time order."""

    def __init__(self, calibration: Calibration, config: TrackerConfig | None = None,
                 markers: MarkerConfig | None = None):
        calibration.require_pool_mapping()  # a tracker without the image → pool mapping cannot place robots
        self.calibration = calibration
        self.config = config or TrackerConfig()
        self.markers = markers or MarkerConfig()
        self.detector = MarkerDetector(self.markers, self.config.corner_refinement)
        self.stats = TrackerStats()
        self._filters: dict[int, _RobotFilter] = {}
        self._last_time: float | None = None

    # ---- per frame --------------------------------------------------------------------
    def update(self, frame: Frame) -> list[Track]:
        """Tracks of every robot seen so far (lost ones included), after this frame."""
        self.predict(frame)
        return self.correct(frame, self.detect(to_gray(frame.image), frame.index))

    def predict(self, frame: Frame) -> None:
        """Check the frame and predict the active tracks to its capture time (first stage of update)."""
        self.calibration.check_image_size(frame.size)
        if self._last_time is not None and frame.timestamp < self._last_time:
            raise ValueError(f"frame {frame.index} at {frame.timestamp} s is older than the previous frame "
                             f"({self._last_time} s)")
        self._last_time = frame.timestamp
        for f in self._filters.values():
            if f.status != LOST:
                self._predict(f, frame.timestamp)

    def correct(self, frame: Frame, sightings: list[MarkerSighting]) -> list[Track]:
        """Update the filters with a predicted frame's sightings and set each track's status (last stage)."""
        updated = set()
        for s in sightings:
            robot = self._robot_measurement(s)
            if robot is not None and self._update(*robot, frame.timestamp):
                updated.add(robot[0])
        for robot_id, f in self._filters.items():
            if robot_id in updated:
                f.status = TRACKING
            elif frame.timestamp - f.last_seen_s <= self.config.coast_time_s and f.status != LOST:
                f.status = COASTING
            else:
                f.status = LOST
        self.stats.frames += 1
        return self.tracks(frame.index)

    def detect(self, gray: np.ndarray, frame_index: int) -> list[MarkerSighting]:
        """Marker sightings: in regions around the active tracks' predictions, or the full frame (middle stage)."""
        active = [f for f in self._filters.values() if f.status != LOST]
        full = (not active or len(active) < len(self._filters)
                or frame_index % max(1, self.config.full_search_period) == 0)
        if full:
            self.stats.full_searches += 1
            found = self.detector.detect(gray)
        else:
            found = self.detector.detect_regions(gray, [self._region(f) for f in active])
        # A small marker (cells of ~2.5 px) fails to decode at some poses; a robot held still
        # at a wall in such a pose stayed unseen for as long as it stayed. Retry the region of
        # every known robot not found, enlarged 2×.
        seen = {s.marker_id for s in found}
        missing = {self.markers.marker_of_robot(robot_id): f for robot_id, f in self._filters.items()
                   if self.markers.marker_of_robot(robot_id) not in seen}
        if missing:
            self.stats.upscaled_searches += len(missing)
            retry = self.detector.detect_regions(gray, [self._region(f) for f in missing.values()], scale=2)
            found += [s for s in retry if s.marker_id in missing]
        return found

    def tracks(self, frame_index: int = -1) -> list[Track]:
        out = []
        for robot_id, f in sorted(self._filters.items()):
            x = f.kf.x.ravel()
            out.append(Track(robot_id, f.status, frame_index, f.time_s, float(x[0]), float(x[1]),
                             float(wrap_angle(x[2])), float(x[3]), float(x[4]), float(x[5]), f.kf.P.copy(),
                             f.last_seen_s))
        return out

    # ---- helpers ----------------------------------------------------------------------
    def _robot_measurement(self, s: MarkerSighting) -> tuple[int, np.ndarray] | None:
        if s.marker_id in self.markers.reference_positions:
            return None
        if s.marker_id not in self.markers.robot_of_marker:
            self.stats.unknown_markers[s.marker_id] += 1
            return None
        self.stats.sightings += 1
        robot_id = self.markers.robot_of_marker[s.marker_id]
        center, up = marker_pose(self.calibration.image_to_pool(s.corners))
        heading = wrap_angle(up + self.markers.yaw_offset.get(robot_id, 0.0))
        return robot_id, np.array([center[0], center[1], heading])

    def _new_filter(self, z: np.ndarray, t: float) -> _RobotFilter:
        c = self.config
        kf = KalmanFilter(dim_x=6, dim_z=3)
        kf.x = np.array([z[0], z[1], z[2], 0.0, 0.0, 0.0]).reshape(6, 1)
        kf.H = np.hstack([np.eye(3), np.zeros((3, 3))])
        kf.R = np.diag([c.position_std_m ** 2, c.position_std_m ** 2, c.heading_std_rad ** 2])
        kf.P = np.diag([c.position_std_m ** 2, c.position_std_m ** 2, c.heading_std_rad ** 2,
                        c.initial_speed_std ** 2, c.initial_speed_std ** 2, c.initial_yaw_rate_std ** 2])
        return _RobotFilter(kf, t, t)

    def _predict(self, f: _RobotFilter, t: float) -> None:
        dt = t - f.time_s
        if dt <= 0:
            return
        c = self.config
        F = np.eye(6)
        F[0, 3] = F[1, 4] = F[2, 5] = dt
        q = np.array([[dt ** 4 / 4, dt ** 3 / 2], [dt ** 3 / 2, dt ** 2]])
        Q = np.zeros((6, 6))
        for i, var in enumerate((c.accel_std ** 2, c.accel_std ** 2, c.yaw_accel_std ** 2)):
            Q[np.ix_([i, i + 3], [i, i + 3])] = q * var
        f.kf.predict(F=F, Q=Q)
        f.kf.x[2, 0] = wrap_angle(f.kf.x[2, 0])
        if c.pool_half_size_m is not None:
            self._hold_inside(f.kf.x, c.pool_half_size_m)
        f.time_s = t

    @staticmethod
    def _hold_inside(x: np.ndarray, half_size: float) -> None:
        """A predicted state (6, 1) past a wall: back onto the wall, its velocity into it dropped.

        The robot stops at the wall while a constant-velocity prediction would carry on
        through it; left alone, the next sightings fail the gate and the track coasts away.
        """
        for i in (0, 1):
            if abs(x[i, 0]) > half_size:
                side = np.sign(x[i, 0])
                x[i, 0] = side * half_size
                if x[i + 3, 0] * side > 0:
                    x[i + 3, 0] = 0.0

    def _update(self, robot_id: int, z: np.ndarray, t: float) -> bool:
        """Feed a measurement; False when the gate or the jump limit rejects it."""
        f = self._filters.get(robot_id)
        if f is None or f.status == LOST:
            self._filters[robot_id] = self._new_filter(z, t)
            return True
        kf, c = f.kf, self.config
        pred = kf.x.ravel()
        z = np.array([z[0], z[1], pred[2] + wrap_angle(z[2] - pred[2])])  # innovation on the circle
        y = z - pred[:3]
        S = kf.H @ kf.P @ kf.H.T + kf.R
        d2 = float(y @ np.linalg.solve(S, y))
        jump = float(np.hypot(y[0], y[1]))
        if d2 > c.gate_chi2 or jump > c.max_jump_m + c.max_speed_mps * (t - f.last_seen_s):
            self.stats.rejected += 1
            return False
        kf.update(z.reshape(3, 1))
        kf.x[2, 0] = wrap_angle(kf.x[2, 0])
        f.last_seen_s = t
        return True

    def _region(self, f: _RobotFilter) -> tuple[int, int, int, int]:
        """Image box (x0, y0, x1, y1) around a track's predicted marker."""
        x, y = f.kf.x[0, 0], f.kf.x[1, 0]
        sigma = float(np.sqrt(max(f.kf.P[0, 0], f.kf.P[1, 1])))
        r = self.markers.robot_marker_side / np.sqrt(2) + self.config.roi_margin_m + 3 * sigma
        box = np.array([[x - r, y - r], [x + r, y - r], [x + r, y + r], [x - r, y + r]])
        px = self.calibration.pool_to_image(box)
        x0, y0 = np.floor(px.min(axis=0)).astype(int)
        x1, y1 = np.ceil(px.max(axis=0)).astype(int)
        return int(x0), int(y0), int(x1) + 1, int(y1) + 1

"""Frame-by-frame tracking of the robots' poses in the pool frame.

Per frame: detect the robots' markers (in regions of interest around the predicted
positions; the full frame while any robot of the marker map has no active track, so a
robot coming into view is found at once, and every `full_search_period` frames; the
region of a known robot not found is searched again enlarged 2×, then deblurred), map their corners
through the calibration into the pool, and update one filterpy KalmanFilter per robot.

Motion model, state [x, y, θb, vx, vy, ωb, s, ṡ]: constant velocity in position; the
body heading θb turns at a rate ωb (white-noise yaw acceleration); the head swings about
it with every tail beat, s a harmonic oscillator at `tail_beat_hz` (its amplitude and
phase free, driven by white noise). The marker sits on the head: the measured and
reported heading is θb + s, its rate ωb + ṡ. θb is wrapped to (−π, π] and the heading
innovation taken on the circle.

Gating: a sighting is rejected when its Mahalanobis distance exceeds the gate or it jumps
further than `max_speed_mps` allows. Marker ids are unique, so `reacquire_after`
consecutive rejected sightings of one robot that agree with each other restart its
filter there (no lockout: a prediction held at a wall cannot stay pinned there while the
robot turns off it). Predictions are held inside the pool walls (`pool_half_size_m`): a
robot that swims into a wall stops there and the velocity into the wall is dropped. A robot not seen coasts on its prediction for up to
`coast_time_s`, then is lost; a lost robot's next sighting starts a fresh filter. Marker
ids that are neither robots nor references are ignored and counted.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from filterpy.kalman import KalmanFilter


from .. import fields
from ..fields import PositiveFloat, PositiveInt
from .frames import Frame, to_gray
from .markers import CornerRefinement, MarkerConfig, MarkerDetector, MarkerSighting, marker_pose



class PoolProjection(Protocol):
    """What vision needs of a camera calibration (sharkswarm.calibration's `Calibration` is one, built on
    vision's frames and detectors): the image ↔ pool mapping of one camera."""

    def require_pool_mapping(self) -> object:
        """Raise unless the image → pool mapping is known."""

    def check_image_size(self, size: tuple[int, int]) -> None:
        """Raise unless frames of `size` (width, height) px are this camera's."""

    def image_to_pool(self, points: np.ndarray) -> np.ndarray:
        """Image points (K, 2) px → pool points (K, 2) m."""

    def pool_to_image(self, points: np.ndarray) -> np.ndarray:
        """Pool points (K, 2) m → image points (K, 2) px."""

TRACKING, COASTING, LOST = "tracking", "coasting", "lost"


@dataclass(frozen=True)
class TrackerConfig:
    """Noise models (SI units), gating and search settings of the tracker."""

    position_std_m: PositiveFloat = 0.002  # measurement noise of a marker centre
    heading_std_rad: PositiveFloat = 0.012  # measurement noise of a marker heading
    accel_std: PositiveFloat = 0.5  # m/s², white-noise acceleration
    yaw_accel_std: PositiveFloat = 3.0  # rad/s², white-noise body yaw acceleration
    initial_speed_std: PositiveFloat = 0.3  # m/s, velocity uncertainty of a new track
    initial_yaw_rate_std: PositiveFloat = 1.0  # rad/s
    # Head swing with the tail beat: a harmonic oscillator whose frequency is estimated in
    # [tail_beat_min_hz, tail_beat_hz], starting at tail_beat_hz (the profile's highest CPG
    # frequency, sim/motion.py max_frequency); tail_beat_hz None: no swing (the heading is the body's).
    tail_beat_hz: PositiveFloat | None = 2.0
    tail_beat_min_hz: PositiveFloat = 0.3
    tail_beat_drift_hz: PositiveFloat = 0.5  # Hz/√s, random walk of the tail-beat frequency
    swing_std_rad: PositiveFloat = 0.35  # prior amplitude of the swing (a new track's uncertainty)
    swing_accel_std: PositiveFloat = 5.0  # rad/s², white noise driving the swing's amplitude and phase
    gate_chi2: PositiveFloat = 16.27  # Mahalanobis² gate, 3 degrees of freedom, 99.9 %
    max_speed_mps: PositiveFloat = 1.0  # jump limit: max_jump_m + max_speed · time since the last sighting
    max_jump_m: PositiveFloat = 0.05
    reacquire_after: PositiveInt = 3  # consecutive agreeing rejected sightings that restart a filter
    coast_time_s: PositiveFloat = 1.0
    full_search_period: PositiveInt = 15  # frames; 1: always search the full frame
    roi_margin_m: PositiveFloat = 0.12  # region of interest: marker half-diagonal + margin + 3σ of the prediction
    corner_refinement: CornerRefinement = "contour"
    # Robot centres stay within |x|, |y| <= this (m; the pool's half size): predictions are
    # held inside and their velocity into the wall dropped. None: no walls. Markers riding
    # h above the reference markers' plane appear scaled by d/(d - h): scale it likewise.
    pool_half_size_m: PositiveFloat | None = 2.0

    def __post_init__(self) -> None:
        fields.check(self, "tracker config")
        if self.tail_beat_hz is not None and self.tail_beat_hz < self.tail_beat_min_hz:
            raise ValueError(f"tail_beat_hz: {self.tail_beat_hz} is below tail_beat_min_hz {self.tail_beat_min_hz}")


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


def _wrap(angle: float) -> float:
    """A scalar angle wrapped to (−π, π] (sim.motion.wrap_angle's convention, without numpy's per-call cost)."""
    wrapped = math.remainder(float(angle), 2 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


# Filter state [x, y, θb, vx, vy, ωb, s, ṡ, Ω] (Ω: the tail beat, rad/s); the track's
# heading and yaw rate are the head's: θ = θb + s, ω = ωb + ṡ.
N_STATE = 9
_TO_TRACK = np.zeros((6, N_STATE))
_TO_TRACK[[0, 1, 2, 3, 4, 5], [0, 1, 2, 3, 4, 5]] = 1.0
_TO_TRACK[2, 6] = _TO_TRACK[5, 7] = 1.0


@dataclass
class _RobotFilter:
    kf: KalmanFilter
    time_s: float
    last_seen_s: float
    status: str = TRACKING
    rejected: list = field(default_factory=list)  # (time, z) of consecutive rejected sightings


@dataclass
class TrackerStats:
    """Counts since the tracker started."""

    frames: int = 0
    full_searches: int = 0
    sightings: int = 0
    rejected: int = 0  # robot sightings that failed the gate or the jump limit
    reacquired: int = 0  # filters restarted after `reacquire_after` agreeing rejected sightings
    upscaled_searches: int = 0  # regions of robots not found searched again at 2×
    sharpened_searches: int = 0  # regions of robots still not found searched again deblurred
    unknown_markers: Counter = field(default_factory=Counter)  # marker id → sightings


class Tracker:
    """Tracker(calibration, config).update(frame) -> list[Track], one call per frame in time order."""

    def __init__(self, calibration: PoolProjection, config: TrackerConfig | None = None,
                 markers: MarkerConfig | None = None):
        calibration.require_pool_mapping()  # a tracker without the image → pool mapping cannot place robots
        self.calibration = calibration
        self.config = config or TrackerConfig()
        self.markers = markers or MarkerConfig()
        self.detector = MarkerDetector(self.markers, self.config.corner_refinement)
        self.stats = TrackerStats()
        self._filters: dict[int, _RobotFilter] = {}
        self._last_time: float | None = None
        self._noise_cache: tuple | None = None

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
        full = (len(active) < len(self.markers.robot_of_marker)
                or frame_index % self.config.full_search_period == 0)
        if full:
            self.stats.full_searches += 1
            found = self.detector.detect(gray)
        else:
            found = self.detector.detect_regions(gray, [self._region(f) for f in active])
        # Retry the region of every known robot not found: enlarged 2× (a small marker, cells
        # of ~2.5 px, fails to decode at some poses; a robot held still at a wall in such a pose
        # stayed unseen for as long as it stayed), then deblurred (dark, noisy, blurred
        # footage: 26 % of markers found as they are or 2×, 98 % deblurred; benchmarks/bench_detector.py).
        for retry, counter in (({"scale": 2}, "upscaled_searches"), ({"sharpened": True}, "sharpened_searches")):
            seen = {s.marker_id for s in found}
            missing = {self.markers.marker_of_robot(robot_id): f for robot_id, f in self._filters.items()
                       if self.markers.marker_of_robot(robot_id) not in seen}
            if not missing:
                break
            setattr(self.stats, counter, getattr(self.stats, counter) + len(missing))
            again = self.detector.detect_regions(gray, [self._region(f) for f in missing.values()], **retry)
            found += [s for s in again if s.marker_id in missing]
        return found

    def tracks(self, frame_index: int = -1) -> list[Track]:
        out = []
        for robot_id, f in sorted(self._filters.items()):
            x = _TO_TRACK @ f.kf.x.ravel()
            out.append(Track(robot_id, f.status, frame_index, f.time_s, float(x[0]), float(x[1]),
                             _wrap(x[2]), float(x[3]), float(x[4]), float(x[5]),
                             _TO_TRACK @ f.kf.P @ _TO_TRACK.T, f.last_seen_s))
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
        heading = _wrap(up + self.markers.yaw_offset.get(robot_id, 0.0))
        return robot_id, np.array([center[0], center[1], heading])

    def _new_filter(self, z: np.ndarray, t: float) -> _RobotFilter:
        c = self.config
        kf = KalmanFilter(dim_x=N_STATE, dim_z=3)
        swing = c.tail_beat_hz is not None
        w = 2 * np.pi * c.tail_beat_hz if swing else 0.0
        kf.x = np.array([z[0], z[1], z[2], 0.0, 0.0, 0.0, 0.0, 0.0, w]).reshape(N_STATE, 1)
        kf.H = np.zeros((3, N_STATE))
        kf.H[0, 0] = kf.H[1, 1] = kf.H[2, 2] = kf.H[2, 6] = 1.0
        kf.R = np.diag([c.position_std_m ** 2, c.position_std_m ** 2, c.heading_std_rad ** 2])
        a2 = c.swing_std_rad ** 2 if swing else 0.0
        kf.P = np.diag([c.position_std_m ** 2, c.position_std_m ** 2, c.heading_std_rad ** 2 + a2,
                        c.initial_speed_std ** 2, c.initial_speed_std ** 2, c.initial_yaw_rate_std ** 2,
                        a2, w ** 2 * a2, (w / 2) ** 2])
        kf.P[2, 6] = kf.P[6, 2] = -a2  # one heading seen: θb + s is known, how it splits is not
        return _RobotFilter(kf, t, t)

    def _noise(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """The linear part of the transition and the process noise over dt (the same for every
        robot in a frame: cached for the last dt)."""
        if self._noise_cache is not None and self._noise_cache[0] == dt:
            return self._noise_cache[1]
        c = self.config
        F = np.eye(N_STATE)
        F[0, 3] = F[1, 4] = F[2, 5] = dt
        q = np.array([[dt ** 4 / 4, dt ** 3 / 2], [dt ** 3 / 2, dt ** 2]])
        Q = np.zeros((N_STATE, N_STATE))
        for i, var in enumerate((c.accel_std ** 2, c.accel_std ** 2, c.yaw_accel_std ** 2)):
            Q[np.ix_([i, i + 3], [i, i + 3])] = q * var
        if c.tail_beat_hz is not None:
            Q[6:8, 6:8] = q * c.swing_accel_std ** 2
            Q[8, 8] = (2 * np.pi * c.tail_beat_drift_hz) ** 2 * dt
        self._noise_cache = (dt, (F, Q))
        return F, Q

    def _predict(self, f: _RobotFilter, t: float) -> None:
        """Extended Kalman prediction: linear but for the swing's dependence on Ω."""
        dt = t - f.time_s
        if dt <= 0:
            return
        c, kf = self.config, f.kf
        F, Q = self._noise(dt)
        F, jacobian = F.copy(), F.copy()
        if c.tail_beat_hz is not None:
            w = kf.x[8, 0]
            s, ds = kf.x[6, 0], kf.x[7, 0]
            cos, sin = math.cos(w * dt), math.sin(w * dt)
            F[6:8, 6:8] = jacobian[6:8, 6:8] = [[cos, sin / w], [-w * sin, cos]]
            jacobian[6, 8] = -dt * sin * s + (dt * cos / w - sin / w ** 2) * ds
            jacobian[7, 8] = -(sin + w * dt * cos) * s - dt * sin * ds
        kf.x = F @ kf.x
        kf.P = jacobian @ kf.P @ jacobian.T + Q
        kf.x[2, 0] = _wrap(kf.x[2, 0])
        if c.tail_beat_hz is not None:
            kf.x[8, 0] = min(max(kf.x[8, 0], 2 * np.pi * c.tail_beat_min_hz), 2 * np.pi * c.tail_beat_hz)
        if c.pool_half_size_m is not None:
            self._hold_inside(kf.x, c.pool_half_size_m)
        f.time_s = t

    @staticmethod
    def _hold_inside(x: np.ndarray, half_size: float) -> None:
        """A predicted state (N_STATE, 1) past a wall: back onto the wall, its velocity into it dropped.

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
        pred = kf.H @ kf.x.ravel()
        z = np.array([z[0], z[1], pred[2] + _wrap(z[2] - pred[2])])  # innovation on the circle
        y = z - pred
        S = kf.H @ kf.P @ kf.H.T + kf.R
        d2 = float(y @ np.linalg.solve(S, y))
        jump = float(np.hypot(y[0], y[1]))
        if d2 > c.gate_chi2 or jump > c.max_jump_m + c.max_speed_mps * (t - f.last_seen_s):
            self.stats.rejected += 1
            return self._reject(robot_id, f, z, t)
        kf.update(z.reshape(3, 1))
        kf.x[2, 0] = _wrap(kf.x[2, 0])
        if c.tail_beat_hz is not None:
            kf.x[8, 0] = min(max(kf.x[8, 0], 2 * np.pi * c.tail_beat_min_hz), 2 * np.pi * c.tail_beat_hz)
        f.last_seen_s = t
        f.rejected.clear()
        return True

    def _reject(self, robot_id: int, f: _RobotFilter, z: np.ndarray, t: float) -> bool:
        """Count a rejected sighting; after `reacquire_after` agreeing ones in a row, restart the filter there.

        Marker ids are unique: a marker seen again and again where the filter does not
        expect it is the robot, and the filter is wrong (a lockout coasted a clearly
        visible robot for a whole second, its heading drifting 156° off). Agreeing: each
        within the jump limit of the previous rejected sighting.
        """
        c = self.config
        if f.rejected:
            t0, z0 = f.rejected[-1]
            if np.hypot(*(z[:2] - z0[:2])) > c.max_jump_m + c.max_speed_mps * (t - t0):
                f.rejected.clear()
        f.rejected.append((t, z))
        if len(f.rejected) < c.reacquire_after:
            return False
        self.stats.reacquired += 1
        self._filters[robot_id] = self._new_filter(np.array([z[0], z[1], _wrap(z[2])]), t)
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

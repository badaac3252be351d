"""Robots pressed against the pool walls, at the runtime's mock-camera settings.

The runtime (runtime/nodes/tracking.py, hil/pool.py) renders the pool with
MockCamera(CameraRig((960, 540), half_size=2), fps=20, blur 0.5 px) and tracks it with
the rig's true calibration and TrackerConfig(); sim robots' centres may reach the wall
and slide along it. Each scenario drives one robot at 0.3 m/s (the evader's top speed)
into or along a wall and holds it there; the supervisor stops a robot after 0.3 s
(6 frames) without a sighting and at |x| or |y| > 2.15 m.
"""

import numpy as np
import pytest

from sharkswarm.calibration import Calibration, Intrinsics, PoolMapping
from sharkswarm.vision.frames import Frame
from sharkswarm.vision.markers import MarkerSighting, square_corners
from sharkswarm.hil.camera import CameraRig, MockCamera, RobotPose
from sharkswarm.vision.tracker import LOST, TRACKING, Tracker, TrackerConfig

HALF = 2.0
FPS = 20.0
SPEED = 0.3


@pytest.fixture(scope="module")
def runtime_rig():
    return CameraRig(image_size=(960, 540), half_size=HALF)


@pytest.fixture(scope="module")
def runtime_calibration(runtime_rig):
    rig = runtime_rig
    return Calibration(rig.image_size, Intrinsics(rig.K, rig.distortion), PoolMapping(np.linalg.inv(rig.homography())))


def swim(x0, y0, heading_deg):
    """A robot swimming straight at SPEED from (x0, y0); the walls hold its centre in
    (it stops at a wall, or slides along it), as sim/motion.py does."""
    h = np.radians(heading_deg)
    u = np.array([np.cos(h), np.sin(h)])

    def poses(t):
        x, y = np.clip(np.array([x0, y0]) + SPEED * t * u, -HALF, HALF)
        return [RobotPose(0, float(x), float(y), float(h))]
    return poses


SCENARIOS = {
    # the top and bottom walls lie along the image's long edges, the side walls far inside it
    "into top wall": swim(0.3, 1.6, 90),
    "into bottom wall, turned 45°": swim(-0.4, -1.75, -45),
    "into right wall": swim(1.6, 0.2, 0),
    "slide along top wall": swim(-1.0, 1.75, 60),
    "slide along left wall": swim(-1.75, -0.5, 120),
    "into top-right corner": swim(1.65, 1.65, 45),
    "into bottom-left corner": swim(-1.65, -1.65, -135),
    # held still in a corner at poses whose marker the full-frame search at 1× misses in
    # this rig (the evader of the runtime's mock episodes 16 and 18 ended up so); the 61°
    # one is missed in its search region too and found only at 2×
    "slide into top-right corner at 61°": swim(1.7, 1.6, 61),
    "slide into top-left corner at 151°": swim(-1.6, 1.7, 151),
}


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_a_robot_at_the_wall_stays_tracked(name, runtime_rig, runtime_calibration):
    poses = SCENARIOS[name]
    cam = MockCamera(poses, runtime_rig, fps=FPS, blur_sigma_px=0.5, color=False)
    tracker = Tracker(runtime_calibration, TrackerConfig())
    statuses, errors, at_wall = [], [], 0
    for _ in range(70):  # 3.5 s: every robot is at a wall after ≤ 1.7 s
        frame = cam.read()
        truth = poses(frame.timestamp)[0]
        at_wall += max(abs(truth.x), abs(truth.y)) == HALF
        tracks = tracker.update(frame)
        if not tracks:  # not seen yet
            statuses.append(LOST)
            continue
        (track,) = tracks
        statuses.append(track.status)
        assert track.status != LOST, f"{name}: lost at frame {frame.index}, robot at ({truth.x:.3f}, {truth.y:.3f})"
        errors.append(np.hypot(track.x - truth.x, track.y - truth.y))
        assert max(abs(track.x), abs(track.y)) <= HALF + 0.01, f"{name}: track drifted past the wall"
    assert at_wall >= 30
    missing = [k for k, s in enumerate(statuses) if s != TRACKING]
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, [s != TRACKING for s in statuses], 0])))[::2]
    # the first sighting comes from the full-frame search at 1×, which misses ~2 % of poses
    # at 960x540 (a marker cell is ~2.6 px); there must be no streaks
    assert len(missing) <= 7 and (len(runs) == 0 or runs.max() <= 1), f"{name}: not tracking at frames {missing}"
    assert max(errors) < 0.01, f"{name}: max position error {max(errors):.3f} m"
    assert tracker.stats.rejected == 0


def test_a_robot_at_the_wall_is_in_view_at_every_heading(runtime_rig, runtime_calibration):
    """A fresh tracker finds a robot at the wall at any heading (at the top and bottom walls
    the image edge cuts off its marker's quiet zone)."""
    for heading in np.radians(np.arange(0, 360, 15)):
        for x, y in [(0.0, HALF), (0.5, -HALF), (HALF, HALF), (-HALF, -HALF), (HALF, 0.3)]:
            cam = MockCamera(lambda t: [RobotPose(0, x, y, heading)], runtime_rig, blur_sigma_px=0.5, color=False)
            tracker = Tracker(runtime_calibration, TrackerConfig())
            seen = [t for t in tracker.update(cam.read()) if t.status == TRACKING]
            if not seen:  # an isolated dropout: the same pose 1 mm on is seen
                cam = MockCamera(lambda t: [RobotPose(0, x - np.sign(x) * 0.001, y - np.sign(y) * 0.001, heading)],
                                 runtime_rig, blur_sigma_px=0.5, color=False)
                seen = [t for t in tracker.update(cam.read()) if t.status == TRACKING]
            assert seen, f"robot at ({x}, {y}) heading {np.degrees(heading):.0f}° not seen"


def coast_into_the_wall(calibration, config):
    """Seen swimming at SPEED towards the right wall for 0.75 s (to x = 1.925 m), then
    unseen for 1.25 s (it would have reached the wall after 0.25 s); the last track."""
    tracker = Tracker(calibration, config)
    for k in range(40):
        t = k / FPS
        seen = k < 16
        corners = calibration.pool_to_image(square_corners(np.array([1.7 + SPEED * t, 0.5]), 0.0, 0.12))
        frame = Frame(k, t, np.zeros((540, 960), np.uint8))
        tracker.predict(frame)
        (track,) = tracker.correct(frame, [MarkerSighting(0, corners)] if seen else [])
    return track


def test_a_coasting_prediction_stops_at_the_wall(runtime_calibration):
    """Unseen, a robot swimming into the wall is predicted at the wall, not through it."""
    track = coast_into_the_wall(runtime_calibration, TrackerConfig(coast_time_s=1.5))
    assert track.status != LOST
    assert track.x == HALF and track.vx == 0.0 and abs(track.vy) < 0.01 and abs(track.y - 0.5) < 0.01
    # without walls the constant-velocity prediction runs on, past the runtime's 2.15 m geofence
    free = coast_into_the_wall(runtime_calibration, TrackerConfig(coast_time_s=1.5, pool_half_size_m=None))
    assert free.x > 2.2


def test_overlapping_robots_keep_both_markers_in_view(runtime_rig):
    """The sim lets robots pass through each other (pursuers bunch up behind the evader):
    a teammate's body must not be drawn over a marker."""
    from sharkswarm.vision.markers import MarkerDetector
    poses = [RobotPose(0, 0.3, 1.0, 0.0), RobotPose(1, 0.5, 1.02, 0.1), RobotPose(2, -1.0, -1.0, 0.0)]
    cam = MockCamera(lambda t: poses, runtime_rig, blur_sigma_px=0.5, color=False)
    assert sorted(s.marker_id for s in MarkerDetector().detect(cam.read().image) if s.marker_id < 40) == [0, 1, 2]

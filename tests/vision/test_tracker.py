import numpy as np
import pytest

from sharkswarm.calibration import Calibration, CalibrationError
from sharkswarm.vision.frames import Frame
from sharkswarm.vision.markers import MarkerConfig, MarkerSighting, square_corners
from sharkswarm.hil.camera import MockCamera, RobotPose
from sharkswarm.vision.tracker import COASTING, LOST, TRACKING, Tracker, TrackerConfig

BLANK = np.zeros((1080, 1920), np.uint8)


def sighting(calibration, robot_id, x, y, heading):
    corners = calibration.pool_to_image(square_corners(np.array([x, y]), heading, 0.12))
    return MarkerSighting(robot_id, corners)


def feed(tracker, index, t, sightings):
    frame = Frame(index, t, BLANK)
    tracker.predict(frame)
    return {tr.robot_id: tr for tr in tracker.correct(frame, sightings)}


def test_tracks_a_mock_sequence_to_millimetres(rig, calibration, circling_poses):
    cam = MockCamera(circling_poses, rig, noise_std=4.0, blur_sigma_px=0.8, lighting_gradient=0.3)
    tracker = Tracker(calibration, markers=MarkerConfig(robot_of_marker={0: 0, 1: 1, 2: 2}))
    pos_err, head_err = [], []
    for _ in range(45):
        frame = cam.read()
        truth = {p.robot_id: p for p in circling_poses(frame.timestamp)}
        tracks = tracker.update(frame)
        assert [t.robot_id for t in tracks] == [0, 1, 2] and all(t.status == TRACKING for t in tracks)
        if frame.index >= 10:  # after the velocity has converged
            for t in tracks:
                p = truth[t.robot_id]
                pos_err.append(np.hypot(t.x - p.x, t.y - p.y))
                head_err.append(np.angle(np.exp(1j * (t.heading - p.heading))))
    assert np.sqrt(np.mean(np.square(pos_err))) < 0.003
    assert np.degrees(np.sqrt(np.mean(np.square(head_err)))) < 1.0
    v = tracks[2]
    assert abs(np.hypot(v.vx, v.vy) - 0.3) < 0.03  # robot 2 swims at 0.3 m/s
    # every robot of the marker map is tracked: regions of interest, a full search every 15 frames
    assert tracker.stats.full_searches == 3


def test_heading_wraps_across_pi(calibration):
    tracker = Tracker(calibration)
    rate = 1.0  # rad/s, turning counter-clockwise through +π into −π
    for k in range(40):
        t = k / 30
        heading = float(np.angle(np.exp(1j * (np.pi - 0.6 + rate * t))))
        tracks = feed(tracker, k, t, [sighting(calibration, 0, 0.2, 0.1, heading)])
        track = tracks[0]
        assert track.status == TRACKING and -np.pi < track.heading <= np.pi
        assert abs(np.angle(np.exp(1j * (track.heading - heading)))) < np.radians(1.0)
    assert tracker.stats.rejected == 0
    assert abs(track.yaw_rate - rate) < 0.1


def test_gate_rejects_a_jump_and_the_track_coasts_then_is_lost(calibration):
    config = TrackerConfig(coast_time_s=0.5)
    tracker = Tracker(calibration, config)
    for k in range(10):
        tracks = feed(tracker, k, k / 30, [sighting(calibration, 0, 0.01 * k, 0.0, 0.0)])
    tracks = feed(tracker, 10, 10 / 30, [sighting(calibration, 0, 0.5, 0.3, 0.0)])  # 0.5 m in one frame
    assert tracker.stats.rejected == 1 and tracks[0].status == COASTING
    assert abs(tracks[0].x - 0.1) < 0.005  # the prediction, not the jump
    for k in range(11, 26):
        tracks = feed(tracker, k, k / 30, [])
    assert tracks[0].status == LOST
    tracks = feed(tracker, 26, 26 / 30, [sighting(calibration, 0, 0.5, 0.3, 0.0)])  # re-acquired after lost
    assert tracks[0].status == TRACKING and abs(tracks[0].x - 0.5) < 1e-3


def test_heading_flip_is_gated(calibration):
    tracker = Tracker(calibration)
    for k in range(10):
        feed(tracker, k, k / 30, [sighting(calibration, 3, -0.5, 0.5, 1.0)])
    tracks = feed(tracker, 10, 10 / 30, [sighting(calibration, 3, -0.5, 0.5, 1.0 + np.pi / 2)])
    assert tracker.stats.rejected == 1 and abs(tracks[3].heading - 1.0) < 0.01


def test_unknown_and_reference_markers_give_no_tracks(rig, calibration):
    markers = MarkerConfig(robot_of_marker={0: 0, 20: 9})
    cam = MockCamera(lambda t: [RobotPose(0, 0.5, 0.5, 0.0), RobotPose(9, -0.5, -0.5, 1.0)], rig, markers=markers)
    tracker = Tracker(calibration, TrackerConfig(full_search_period=1))  # default map: ids 0–6 are robots
    for _ in range(3):
        tracks = tracker.update(cam.read())
    assert [t.robot_id for t in tracks] == [0]
    assert tracker.stats.unknown_markers == {20: 3}


def test_refuses_a_frame_of_another_size(calibration):
    tracker = Tracker(calibration)
    with pytest.raises(CalibrationError, match="1280x720 px .* 1920x1080"):
        tracker.update(Frame(0, 0.0, np.zeros((720, 1280), np.uint8)))


def test_refuses_a_calibration_without_pool_mapping():
    with pytest.raises(CalibrationError, match="pool mapping"):
        Tracker(Calibration((1920, 1080)))


def swinging_heading(t, body=0.4, body_rate=0.8, amplitude_deg=20.0, hz=2.0, phase=0.3):
    """A head swinging ±amplitude at the tail beat about a body turning at the profile's limit."""
    return body + body_rate * t + np.radians(amplitude_deg) * np.sin(2 * np.pi * hz * t + phase)


@pytest.mark.parametrize("hz", [2.0, 1.0])
def test_heading_follows_the_tail_beat_swing_through_dropouts(calibration, hz):
    """A nearly stopped robot turning at 0.8 rad/s, its head swinging ±20°, 30 % of sightings
    missing: no sighting rejected and the head's yaw within 2° RMS (the old constant-rate
    model rejected them, coasted and drifted 156° off)."""
    rng = np.random.default_rng(1)
    tracker = Tracker(calibration, markers=MarkerConfig(robot_of_marker={0: 0}))
    errors = []
    for k in range(150):
        t = k / 30
        heading = swinging_heading(t, hz=hz)
        seen = k < 3 or rng.random() > 0.3
        corners = calibration.pool_to_image(square_corners(np.array([0.3 + 0.01 * t, -0.2]), heading, 0.12))
        corners = corners + rng.normal(0, 0.05, corners.shape)
        (track,) = feed(tracker, k, t, [MarkerSighting(0, corners)] if seen else []).values()
        if k >= 45:  # after 1.5 s: the tail-beat frequency has been estimated
            errors.append(np.angle(np.exp(1j * (track.heading - heading))))
    assert tracker.stats.rejected == 0
    assert np.degrees(np.sqrt(np.mean(np.square(errors)))) < 2.0
    assert abs(track.yaw_rate - np.gradient([swinging_heading(t - 1e-3, hz=hz), swinging_heading(t, hz=hz)],
                                            1e-3)[1]) < 0.5  # the head's rate, swing included


def test_a_marker_rejected_again_and_again_restarts_its_track(calibration):
    """Marker ids are unique: consistent sightings the gate rejects re-acquire the robot."""
    tracker = Tracker(calibration, TrackerConfig(reacquire_after=3))
    for k in range(10):
        feed(tracker, k, k / 30, [sighting(calibration, 0, 0.0, 0.0, 0.0)])
    statuses = [feed(tracker, k, k / 30, [sighting(calibration, 0, 0.4, 0.0, 2.0)])[0] for k in range(10, 14)]
    assert [s.status for s in statuses] == [COASTING, COASTING, TRACKING, TRACKING]
    assert tracker.stats.rejected == 3 and tracker.stats.reacquired == 1
    assert abs(statuses[-1].x - 0.4) < 0.003 and abs(statuses[-1].heading - 2.0) < 0.02


def test_isolated_wild_sightings_do_not_restart_a_track(calibration):
    tracker = Tracker(calibration, TrackerConfig(reacquire_after=3))
    for k in range(30):
        x = 0.01 * k
        wild = k in (10, 11, 20, 21)  # pairs of jumps, each pair elsewhere: never three agreeing
        z = (x + (0.5 if k < 15 else -0.6), 0.4) if wild else (x, 0.0)
        feed(tracker, k, k / 30, [sighting(calibration, 0, *z, 0.0)])
    assert tracker.stats.rejected == 4 and tracker.stats.reacquired == 0


def test_a_robot_turning_off_the_wall_is_followed_at_once(calibration):
    """Swimming into the right wall at 0.2 m/s, held there while it turns at 0.8 rad/s, then
    off it, its head swinging ±20° at 2 Hz: every sighting accepted (the gate locked out the
    swinging heading and the prediction stayed held at the wall, 59 rows > 30 cm off)."""
    tracker = Tracker(calibration)
    x, y, heading, dt = 1.8, 0.5, 0.0, 1 / 30
    rows = []
    for k in range(180):
        t = k * dt
        head = heading + np.radians(20) * np.sin(4 * np.pi * t)
        rows.append((feed(tracker, k, t, [sighting(calibration, 0, x, y, head)])[0], x, y))
        if t >= 1.5:
            heading = min(heading + 0.8 * dt, 2.6)
        x = min(x + 0.2 * np.cos(heading) * dt, 2.0)
        y += 0.2 * np.sin(heading) * dt
    assert rows[40][1] == 2.0 and rows[-1][1] < 1.8  # it was held at the wall, then left it
    assert tracker.stats.rejected == 0
    assert all(tr.status == TRACKING and np.hypot(tr.x - x, tr.y - y) < 0.005 for tr, x, y in rows[1:])


def test_a_robot_coming_into_view_is_found_at_once(rig, calibration):
    """Robots 0 and 1 tracked, robot 2 enters at frame 4: tracked in that frame, not at the
    next periodic full-frame search (frame 15)."""
    markers = MarkerConfig(robot_of_marker={0: 0, 1: 1, 2: 2})
    poses = lambda t: [RobotPose(0, -1.0, 0.5, 0.0), RobotPose(1, 1.0, -0.5, 1.0)] + (
        [RobotPose(2, 0.2, 0.2, 2.0)] if t >= 4 / 30 - 1e-9 else [])
    cam = MockCamera(poses, rig, markers=markers, color=False)
    tracker = Tracker(calibration, markers=markers)
    for k in range(6):
        tracks = {t.robot_id: t for t in tracker.update(cam.read())}
        assert (2 in tracks) == (k >= 4) and all(t.status == TRACKING for t in tracks.values())


def test_a_dark_noisy_blurred_marker_is_found_by_the_deblurred_retry(rig, calibration):
    markers = MarkerConfig(robot_of_marker={0: 0})
    cam = MockCamera(lambda t: [RobotPose(0, 0.4, -0.3, 0.7)], rig, markers=markers, gain=0.45, noise_std=12.0,
                     blur_sigma_px=2.0, seed=2, color=False)
    tracker = Tracker(calibration, markers=markers)
    frame = cam.read()
    tracker.correct(frame, [sighting(calibration, 0, 0.4, -0.3, 0.7)])  # a track to search around
    found = {0: 0, "sharpened": 0}
    for _ in range(6):
        frame = cam.read()
        gray = frame.image
        plain = tracker.detector.detect_regions(gray, [tracker._region(tracker._filters[0])])
        found[0] += any(s.marker_id == 0 for s in plain)
        (track,) = tracker.update(frame)
        found["sharpened"] += track.status == TRACKING
    assert found["sharpened"] >= 5 and found["sharpened"] > found[0] and tracker.stats.sharpened_searches >= 1
    assert abs(track.x - 0.4) < 0.005 and abs(track.heading - 0.7) < np.radians(2)


POSITIVE = ["position_std_m", "heading_std_rad", "accel_std", "yaw_accel_std", "initial_speed_std",
            "initial_yaw_rate_std", "tail_beat_hz", "tail_beat_min_hz", "tail_beat_drift_hz", "swing_std_rad",
            "swing_accel_std", "gate_chi2", "max_speed_mps", "max_jump_m", "coast_time_s", "roi_margin_m",
            "pool_half_size_m"]


@pytest.mark.parametrize("field, value", [*((name, 0.0) for name in POSITIVE), ("gate_chi2", float("inf")),
                                          ("reacquire_after", 0), ("full_search_period", 1.5),
                                          ("corner_refinement", "best"), ("max_jump_m", None)])
def test_a_bad_tracker_config_field_is_refused_naming_it(field, value):
    with pytest.raises(ValueError, match=f"^tracker config.{field}: "):
        TrackerConfig(**{field: value})
    assert TrackerConfig(tail_beat_hz=None, pool_half_size_m=None).tail_beat_hz is None  # off

import numpy as np
import pytest

from sharkswarm.calibration import Calibration, CalibrationError
from sharkswarm.vision.frames import Frame
from sharkswarm.vision.markers import MarkerConfig, MarkerSighting, square_corners
from sharkswarm.vision.mock_camera import MockCamera, RobotPose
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

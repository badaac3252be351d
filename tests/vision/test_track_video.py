"""The `shark-runtime calibrate pool` and `track` commands on a mock-camera video."""

import csv

import cv2
import pytest

from sharkswarm.runtime.shell.cli import main
from sharkswarm.hil.camera import MockCamera
from sharkswarm.vision.track_log import CSV_COLUMNS


@pytest.fixture(scope="module")
def pool_video(tmp_path_factory, rig, circling_term):
    circling = circling_term
    terms = [circling(0, (-0.8, 0.5), 0.5, 0.25), circling(2, (0.5, -0.6), 0.6, 0.3, clockwise=True)]
    cam = MockCamera(lambda t: [term(t) for term in terms], rig, noise_std=2.0, blur_sigma_px=0.7)
    path = tmp_path_factory.mktemp("video") / "pool.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, rig.image_size)
    for _ in range(12):
        writer.write(cam.read().image)
    writer.release()
    return path


def test_calibrate_pool_then_track_writes_the_csv(pool_video, tmp_path, capsys):
    calibration, tracks = tmp_path / "cal.json", tmp_path / "tracks.csv"
    assert main(["calibrate", "pool", "--video", str(pool_video), "--out", str(calibration), "--frames", "3"]) == 0
    assert main(["track", "--video", str(pool_video), "--calibration", str(calibration),
                 "--tracks-out", str(tracks), "--annotated-out", str(tmp_path / "out.mp4")]) == 0
    with open(tracks) as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == CSV_COLUMNS == ("frame_index", "time_s", "robot_id", "x_m", "y_m", "heading_rad",
                                             "vx_mps", "vy_mps", "status")
    body = [dict(zip(rows[0], r)) for r in rows[1:]]
    assert len(body) == 12 * 2 and {r["robot_id"] for r in body} == {"0", "2"}
    first = next(r for r in body if r["robot_id"] == "0")
    assert abs(float(first["x_m"]) - (-0.3)) < 0.01 and abs(float(first["y_m"]) - 0.5) < 0.01
    assert (tmp_path / "out.mp4").stat().st_size > 0


def test_missing_video_is_a_clear_error(tmp_path, capsys):
    assert main(["calibrate", "pool", "--video", str(tmp_path / "none.mp4"), "--out", str(tmp_path / "c.json")]) == 2
    assert "video file not found" in capsys.readouterr().err


def test_calibration_for_another_resolution_is_refused(pool_video, tmp_path, capsys):
    from sharkswarm.calibration import Calibration
    calibration = Calibration((1280, 720))
    calibration.save(tmp_path / "small.json")
    assert main(["track", "--video", str(pool_video), "--calibration", str(tmp_path / "small.json"),
                 "--tracks-out", str(tmp_path / "t.csv")]) == 2
    assert "1920x1080 px but the calibration was made for 1280x720" in capsys.readouterr().err


def test_no_reference_markers_in_view(tmp_path, capsys):
    path = tmp_path / "empty.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (640, 480))
    for _ in range(3):
        writer.write(cv2.UMat(480, 640, cv2.CV_8UC3, (120, 120, 120)).get())
    writer.release()
    assert main(["calibrate", "pool", "--video", str(path), "--out", str(tmp_path / "c.json")]) == 2
    assert "no reference markers (ids [40, 41, 42, 43]) in view" in capsys.readouterr().err


def test_a_truncated_video_fails_naming_it_and_keeps_the_rows_before(pool_video, tmp_path, capsys):
    calibration = tmp_path / "cal.json"
    assert main(["calibrate", "pool", "--video", str(pool_video), "--out", str(calibration), "--frames", "3"]) == 0
    data = pool_video.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: 11 * len(data) // 12])  # past the 10 frames the calibration check reads
    tracks = tmp_path / "t.csv"
    assert main(["track", "--video", str(cut), "--calibration", str(calibration), "--tracks-out", str(tracks),
                 "--robots", "0", "2"]) == 2
    assert "cut.avi: ended after" in capsys.readouterr().err
    with open(tracks) as f:
        assert 1 + 2 * 10 <= len(list(csv.reader(f))) < 1 + 2 * 12  # the frames before the cut are kept


def test_a_calibration_from_another_camera_is_refused(pool_video, tmp_path, capsys):
    from sharkswarm.calibration import Intrinsics
    from sharkswarm.calibration.pool import calibrate_pool
    from sharkswarm.hil.camera import CameraRig
    other_rig = CameraRig(tilt_deg=9.0)  # same 1920x1080 image size as the video's rig
    other = calibrate_pool([MockCamera(lambda t: [], other_rig).read()],
                           intrinsics=Intrinsics(other_rig.K, other_rig.distortion))
    other.save(tmp_path / "other.json")
    assert main(["track", "--video", str(pool_video), "--calibration", str(tmp_path / "other.json"),
                 "--tracks-out", str(tmp_path / "t.csv")]) == 2
    err = capsys.readouterr().err
    assert "the calibration does not fit video" in err and "pool.avi" in err and "other.json" in err

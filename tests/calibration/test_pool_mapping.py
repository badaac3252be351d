import numpy as np
import pytest

from sharkswarm.calibration import CalibrationError, Intrinsics
from sharkswarm.calibration.pool import calibrate_pool, check_calibration
from sharkswarm.vision.frames import Frame
from sharkswarm.vision.markers import MarkerConfig
from sharkswarm.hil.camera import CameraRig, MockCamera, RobotPose

RIG = CameraRig(tilt_deg=6.0, roll_deg=2.0, dist_coeffs=(-0.08, 0.01, 0.0, 0.0, 0.0))
INTRINSICS = Intrinsics(RIG.K, RIG.distortion)


def frames(rig=RIG, markers=None, n=2):
    cam = MockCamera(lambda t: [], rig, markers=markers or MarkerConfig(), noise_std=2.0, blur_sigma_px=0.7)
    return [cam.read() for _ in range(n)]


@pytest.mark.parametrize("intrinsics", [INTRINSICS, None], ids=["pnp", "homography"])
def test_pool_mapping_round_trips_to_millimetres(intrinsics):
    rig = RIG if intrinsics is not None else CameraRig(tilt_deg=6.0, roll_deg=2.0)
    cal = calibrate_pool(frames(rig), intrinsics=intrinsics)
    assert set(cal.pool.marker_errors_px) == {40, 41, 42, 43} and cal.pool.rms_error_px < 0.5
    pool = np.random.default_rng(1).uniform(-1.9, 1.9, (100, 2))
    err = np.linalg.norm(cal.image_to_pool(rig.pool_to_image(pool)) - pool, axis=1)
    assert err.max() < 0.004  # m
    np.testing.assert_allclose(cal.pool_to_image(pool), rig.pool_to_image(pool), atol=1.0)


@pytest.mark.parametrize("marker_id", [40, 42])
def test_a_misplaced_reference_marker_is_named(marker_id):
    moved = dict(MarkerConfig().reference_positions)
    x, y = moved[marker_id]
    moved[marker_id] = (x + 0.05, y - 0.04)  # the marker lies 6 cm from where the calibration expects it
    with pytest.raises(CalibrationError, match=f"reference marker {marker_id} is off"):
        calibrate_pool(frames(markers=MarkerConfig(reference_positions=moved)), intrinsics=INTRINSICS)


def test_no_reference_markers_in_view():
    blank = [Frame(0, 0.0, np.full((1080, 1920), 128, np.uint8))]
    with pytest.raises(CalibrationError, match="no reference markers"):
        calibrate_pool(blank)


def test_a_missing_reference_marker_is_named():
    only = MarkerConfig(reference_positions={40: (-1.9, -1.9), 41: (1.9, -1.9), 42: (1.9, 1.9)})
    with pytest.raises(CalibrationError, match=r"reference marker\(s\) \[43\] not seen"):
        calibrate_pool(frames(markers=only, n=1))


def test_frames_of_another_size_than_the_intrinsics():
    with pytest.raises(CalibrationError, match="intrinsics were made for 1280x720"):
        calibrate_pool(frames(n=1), intrinsics=INTRINSICS, image_size=(1280, 720))


SMALL_RIG = CameraRig(image_size=(1280, 720), tilt_deg=6.0)


def hiding(t):
    """A robot lying over reference marker 40 for the first 0.45 s (13 frames at 30 fps), then gone."""
    return [RobotPose(0, -1.9, -1.9, 0.3)] if t < 0.45 else [RobotPose(0, 0.0, 0.0, 0.3)]


def test_a_reference_marker_hidden_in_the_first_frames_is_searched_for():
    cam = MockCamera(hiding, SMALL_RIG, noise_std=2.0)
    frames = [cam.read() for _ in range(20)]
    with pytest.raises(CalibrationError, match=r"reference marker\(s\) \[40\] not seen in 10 frames"):
        calibrate_pool(frames, intrinsics=Intrinsics(SMALL_RIG.K, SMALL_RIG.distortion), search_frames=10)
    cal = calibrate_pool(frames, intrinsics=Intrinsics(SMALL_RIG.K, SMALL_RIG.distortion))
    assert set(cal.pool.marker_errors_px) == {40, 41, 42, 43} and cal.pool.rms_error_px < 0.5


def test_a_calibration_from_another_camera_is_refused_by_the_video():
    video = [MockCamera(lambda t: [], SMALL_RIG, noise_std=2.0).read() for _ in range(2)]
    own = calibrate_pool(video, intrinsics=Intrinsics(SMALL_RIG.K, SMALL_RIG.distortion))
    assert max(check_calibration(video, own).values()) < 0.5
    other_rig = CameraRig(image_size=(1280, 720), tilt_deg=9.0, roll_deg=1.0)  # same image size
    other = calibrate_pool([MockCamera(lambda t: [], other_rig).read()],
                           intrinsics=Intrinsics(other_rig.K, other_rig.distortion))
    with pytest.raises(CalibrationError, match=r"does not fit the video: reference marker 4\d is seen .* px .*another camera"):
        check_calibration(video, other)
    with pytest.raises(CalibrationError, match="no reference markers"):
        check_calibration([Frame(0, 0.0, np.full((720, 1280), 150, np.uint8))], own)

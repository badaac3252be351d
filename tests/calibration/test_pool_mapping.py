import numpy as np
import pytest

from sharkswarm.calibration import CalibrationError, Intrinsics
from sharkswarm.calibration.pool import calibrate_pool
from sharkswarm.vision.frames import Frame
from sharkswarm.vision.markers import MarkerConfig
from sharkswarm.vision.mock_camera import CameraRig, MockCamera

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

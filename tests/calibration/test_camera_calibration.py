import numpy as np
import pytest

from sharkswarm.calibration import Calibration, CalibrationError, Intrinsics, PoolMapping
from sharkswarm.hil.camera import CameraRig

RIG = CameraRig(tilt_deg=6.0, dist_coeffs=(-0.1, 0.02, 0.001, -0.001, 0.0))


def exact_calibration():
    return Calibration(RIG.image_size, Intrinsics(RIG.K, RIG.distortion, 0.2, 12),
                       PoolMapping(np.linalg.inv(RIG.homography()), {40: 0.1, 41: 0.2, 42: 0.1, 43: 0.3}, 0.2, 0.001))


def test_image_pool_round_trip_through_distortion():
    cal = exact_calibration()
    pool = np.random.default_rng(0).uniform(-1.9, 1.9, (50, 2))
    pixels = RIG.pool_to_image(pool)
    np.testing.assert_allclose(cal.pool_to_image(pool), pixels, atol=1e-3)
    np.testing.assert_allclose(cal.image_to_pool(pixels), pool, atol=1e-5)


@pytest.mark.parametrize("suffix", [".json", ".toml"])
def test_file_round_trip(tmp_path, suffix):
    cal = exact_calibration()
    cal.save(tmp_path / f"cal{suffix}")
    loaded = Calibration.load(tmp_path / f"cal{suffix}")
    assert loaded.image_size == (1920, 1080) and loaded.pool.marker_errors_px == cal.pool.marker_errors_px
    np.testing.assert_array_equal(loaded.intrinsics.camera_matrix, cal.intrinsics.camera_matrix)
    np.testing.assert_array_equal(loaded.pool.homography, cal.pool.homography)


def test_bad_files_are_errors(tmp_path):
    with pytest.raises(CalibrationError, match="not found"):
        Calibration.load(tmp_path / "none.json")
    (tmp_path / "junk.json").write_text("{not json")
    with pytest.raises(CalibrationError, match="cannot parse"):
        Calibration.load(tmp_path / "junk.json")
    (tmp_path / "other.json").write_text('{"format": "something-else"}')
    with pytest.raises(CalibrationError, match="not a sharkswarm-calibration"):
        Calibration.load(tmp_path / "other.json")
    data = exact_calibration().to_dict()
    data["pool"]["homography_image_to_pool"] = [[1, 0], [0, 1]]
    with pytest.raises(CalibrationError, match="malformed"):
        Calibration.from_dict(data)


def test_image_size_check():
    exact_calibration().check_image_size((1920, 1080))
    with pytest.raises(CalibrationError, match="1280x720 px but the calibration was made for 1920x1080"):
        exact_calibration().check_image_size((1280, 720))

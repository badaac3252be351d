import cv2
import numpy as np
import pytest

from sharkswarm.calibration import CalibrationError
from sharkswarm.calibration.intrinsics import CharucoBoardSpec, calibrate_intrinsics
from sharkswarm.vision.frames import Frame
from sharkswarm.hil.camera import CameraRig

RIG = CameraRig(image_size=(800, 600), camera_matrix=np.array([[700.0, 0, 405], [0, 700.0, 296], [0, 0, 1]]),
                dist_coeffs=(-0.15, 0.05, 0.0, 0.0, 0.0))


def board_views(spec, n):
    """ChArUco board images from varied poses, rendered through RIG (with its distortion)."""
    board = spec.board()
    px_per_m = 2000
    w, h = spec.squares[0] * spec.square_m, spec.squares[1] * spec.square_m
    texture = board.generateImage((int(w * px_per_m), int(h * px_per_m)), marginSize=0)
    tex_to_plane = np.array([[1 / px_per_m, 0, 0], [0, 1 / px_per_m, 0], [0, 0, 1]])  # board y down, as OpenCV's
    maps = RIG.distortion_maps()
    rng = np.random.default_rng(0)
    for k in range(n):
        rvec = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)])
        tvec = np.array([-w / 2 + rng.uniform(-0.05, 0.05), -h / 2 + rng.uniform(-0.04, 0.04), rng.uniform(0.4, 0.55)])
        r = cv2.Rodrigues(rvec)[0]
        tvec = tvec - r @ np.array([w / 2, h / 2, 0]) + np.array([w / 2, h / 2, 0])  # rotate about the board centre
        ideal = cv2.warpPerspective(texture, RIG.plane_homography(rvec, tvec) @ tex_to_plane, RIG.image_size,
                                    borderValue=200)
        yield Frame(k, k / 10, cv2.remap(ideal, maps[0], maps[1], cv2.INTER_LINEAR))


def test_recovers_focal_length_and_distortion():
    spec = CharucoBoardSpec()
    cal = calibrate_intrinsics(board_views(spec, 12), spec)
    i = cal.intrinsics
    assert cal.image_size == (800, 600) and i.n_views >= 10 and i.rms_error_px < 0.5
    assert i.camera_matrix[0, 0] == pytest.approx(700, rel=0.02)
    assert i.camera_matrix[1, 1] == pytest.approx(700, rel=0.02)
    assert i.dist_coeffs[0] == pytest.approx(-0.15, abs=0.05)


def test_too_few_views_is_an_error():
    blank = [Frame(k, 0.0, np.full((600, 800), 128, np.uint8)) for k in range(6)]
    with pytest.raises(CalibrationError, match="only 0 of 6 frames show the ChArUco board"):
        calibrate_intrinsics(blank)


def test_cli_writes_an_intrinsics_file(tmp_path):
    from sharkswarm.calibration import Calibration
    from sharkswarm.runtime.shell.cli import main
    for frame in board_views(CharucoBoardSpec(), 8):
        cv2.imwrite(str(tmp_path / f"view{frame.index:02d}.png"), frame.image)
    assert main(["calibrate", "intrinsics", "--images", str(tmp_path), "--out", str(tmp_path / "cam.toml")]) == 0
    cal = Calibration.load(tmp_path / "cam.toml")
    assert cal.pool is None and cal.intrinsics.camera_matrix[0, 0] == pytest.approx(700, rel=0.03)

"""Camera intrinsics from views of a ChArUco board (CharucoDetector + calibrateCamera)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import cv2
import numpy as np

from sharkswarm.vision.frames import Frame, to_gray

from .camera_calibration import Calibration, CalibrationError, Intrinsics


@dataclass(frozen=True)
class CharucoBoardSpec:
    """The printed board: squares (columns, rows), square and marker sides in m, ArUco dictionary."""

    squares: tuple[int, int] = (7, 5)
    square_m: float = 0.04
    marker_m: float = 0.03
    dictionary: int = cv2.aruco.DICT_5X5_100

    def board(self) -> cv2.aruco.CharucoBoard:
        return cv2.aruco.CharucoBoard(self.squares, self.square_m, self.marker_m,
                                      cv2.aruco.getPredefinedDictionary(self.dictionary))


def calibrate_intrinsics(frames: Iterable[Frame], board: CharucoBoardSpec | None = None,
                         min_views: int = 5, min_corners: int = 8, max_views: int = 40) -> Calibration:
    """Intrinsics from the frames that show at least `min_corners` ChArUco corners.

    At most `max_views` views (evenly spread) are used. Raises CalibrationError when fewer
    than `min_views` frames show the board or the frames differ in size.
    """
    spec = board or CharucoBoardSpec()
    charuco = spec.board()
    detector = cv2.aruco.CharucoDetector(charuco)
    views, size, n_frames = [], None, 0
    for frame in frames:
        n_frames += 1
        if size is not None and frame.size != size:
            raise CalibrationError(f"frame {frame.index} is {frame.size[0]}x{frame.size[1]} px, "
                                   f"earlier frames {size[0]}x{size[1]} px")
        size = frame.size
        corners, ids, _, _ = detector.detectBoard(to_gray(frame.image))
        if ids is None or len(ids) < min_corners:
            continue
        obj, img = charuco.matchImagePoints(corners, ids)
        if obj is not None and len(obj) >= min_corners:
            views.append((obj.astype(np.float32), img.astype(np.float32)))
    if len(views) < min_views:
        raise CalibrationError(f"only {len(views)} of {n_frames} frames show the ChArUco board "
                               f"({spec.squares[0]}x{spec.squares[1]} squares) with >= {min_corners} corners; "
                               f"need {min_views}")
    if len(views) > max_views:
        views = [views[i] for i in np.linspace(0, len(views) - 1, max_views).round().astype(int)]
    rms, k, dist, _, _ = cv2.calibrateCamera([v[0] for v in views], [v[1] for v in views], size, None, None)
    return Calibration(size, Intrinsics(k, dist.ravel(), float(rms), len(views)))

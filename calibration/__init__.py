"""sharkswarm.calibration: camera intrinsics (ChArUco) and the image → pool mapping (reference markers)."""

from .camera_calibration import Calibration, CalibrationError, Intrinsics, PoolMapping

__all__ = ["Calibration", "CalibrationError", "Intrinsics", "PoolMapping"]

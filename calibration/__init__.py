"""sharkswarm.calibration: camera intrinsics (ChArUco) and the image → pool mapping (reference markers).

Imports: vision (frames, marker detection), sim and the core.
"""

from .camera_calibration import Calibration, CalibrationError, Intrinsics, PoolMapping

__all__ = ["Calibration", "CalibrationError", "Intrinsics", "PoolMapping"]

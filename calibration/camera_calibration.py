"""The calibration file: camera intrinsics and the image → pool mapping, with their errors.

One file (JSON, or TOML when the name ends in .toml) holds the image size it was made
for, optionally the intrinsics (camera matrix, distortion, ChArUco reprojection error)
and optionally the pool mapping (homography from undistorted pixels onto the pool
plane, per-reference-marker reprojection errors). `Calibration` maps points both ways.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from datetime import datetime, timezone
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np
import tomli_w

FORMAT = "sharkswarm-calibration"
VERSION = 1


class CalibrationError(ValueError):
    """A calibration that cannot be made, loaded or used for the given images."""


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole camera matrix (px) and OpenCV distortion coefficients (k1, k2, p1, p2, k3, …)."""

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    rms_error_px: float = 0.0
    n_views: int = 0

    def undistort(self, points: np.ndarray) -> np.ndarray:
        """Undistorted pixel coordinates (N, 2) of image points (N, 2)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 1, 2)
        if not np.any(self.dist_coeffs):
            return p.reshape(-1, 2)
        return cv2.undistortPoints(p, self.camera_matrix, self.dist_coeffs, P=self.camera_matrix).reshape(-1, 2)

    def distort(self, points: np.ndarray) -> np.ndarray:
        """Image pixels (N, 2) of undistorted pixel coordinates (N, 2)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if not np.any(self.dist_coeffs):
            return p
        k = self.camera_matrix
        normalized = np.column_stack([(p - k[:2, 2]) / np.diag(k)[:2], np.ones(len(p))])
        img, _ = cv2.projectPoints(normalized, np.zeros(3), np.zeros(3), k, self.dist_coeffs)
        return img.reshape(-1, 2)


@dataclass(frozen=True)
class PoolMapping:
    """Homography from undistorted image pixels onto the pool plane (m), and its errors."""

    homography: np.ndarray  # 3x3, undistorted px → pool m
    marker_errors_px: dict[int, float] = field(default_factory=dict)  # RMS corner reprojection error per marker
    rms_error_px: float = 0.0
    rms_error_m: float = 0.0


@dataclass(frozen=True)
class Calibration:
    """What the tracker needs to turn image points into pool points for one image size."""

    image_size: tuple[int, int]  # (width, height) px
    intrinsics: Intrinsics | None = None
    pool: PoolMapping | None = None

    def check_image_size(self, size: tuple[int, int]) -> None:
        """Raise CalibrationError unless images of `size` (w, h) are what this calibration is for."""
        if tuple(size) != tuple(self.image_size):
            raise CalibrationError(f"frame is {size[0]}x{size[1]} px but the calibration was made for "
                                   f"{self.image_size[0]}x{self.image_size[1]} px images")

    def require_pool_mapping(self) -> PoolMapping:
        """The image → pool mapping; CalibrationError if this calibration has none."""
        if self.pool is None:
            raise CalibrationError("the calibration has no pool mapping (run `shark-runtime calibrate pool`)")
        return self.pool

    def undistort(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        return p if self.intrinsics is None else self.intrinsics.undistort(p)

    def image_to_pool(self, points: np.ndarray) -> np.ndarray:
        """Pool points (N, 2) in m of image pixels (N, 2)."""
        h = self.require_pool_mapping().homography
        return cv2.perspectiveTransform(self.undistort(points)[None], h)[0]

    @cached_property
    def _pool_to_undistorted(self) -> np.ndarray:
        return np.linalg.inv(self.require_pool_mapping().homography)

    def pool_to_image(self, points: np.ndarray) -> np.ndarray:
        """Image pixels (N, 2) of pool points (N, 2) in m."""
        h = self._pool_to_undistorted
        p = cv2.perspectiveTransform(np.asarray(points, dtype=np.float64).reshape(1, -1, 2), h)[0]
        return p if self.intrinsics is None else self.intrinsics.distort(p)

    # ---- file -----------------------------------------------------------------------
    def to_dict(self) -> dict:
        data: dict = {"format": FORMAT, "version": VERSION,
                      "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                      "image_size": list(self.image_size)}
        if self.intrinsics is not None:
            i = self.intrinsics
            data["intrinsics"] = {"camera_matrix": i.camera_matrix.tolist(), "dist_coeffs": i.dist_coeffs.tolist(),
                                  "rms_error_px": i.rms_error_px, "n_views": i.n_views}
        if self.pool is not None:
            p = self.pool
            data["pool"] = {"homography_image_to_pool": p.homography.tolist(),
                            "marker_errors_px": {str(k): v for k, v in p.marker_errors_px.items()},
                            "rms_error_px": p.rms_error_px, "rms_error_m": p.rms_error_m}
        return data

    @classmethod
    def from_dict(cls, data: dict, source: str = "calibration") -> "Calibration":
        if data.get("format") != FORMAT or data.get("version") != VERSION:
            raise CalibrationError(f"{source}: not a {FORMAT} file of version {VERSION}")
        try:
            intrinsics = pool = None
            if "intrinsics" in data:
                d = data["intrinsics"]
                intrinsics = Intrinsics(_matrix(d["camera_matrix"], (3, 3)), np.asarray(d["dist_coeffs"], float).ravel(),
                                        float(d["rms_error_px"]), int(d["n_views"]))
            if "pool" in data:
                d = data["pool"]
                pool = PoolMapping(_matrix(d["homography_image_to_pool"], (3, 3)),
                                   {int(k): float(v) for k, v in d["marker_errors_px"].items()},
                                   float(d["rms_error_px"]), float(d["rms_error_m"]))
            w, h = (int(v) for v in data["image_size"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationError(f"{source}: malformed calibration ({exc!r})") from exc
        return cls((w, h), intrinsics, pool)

    def save(self, path: str | Path) -> None:
        path = Path(path)
        data = self.to_dict()
        text = tomli_w.dumps(data) if path.suffix == ".toml" else json.dumps(data, indent=2)
        path.write_text(text)

    @classmethod
    def load(cls, path: str | Path) -> "Calibration":
        path = Path(path)
        if not path.is_file():
            raise CalibrationError(f"calibration file not found: {path}")
        try:
            text = path.read_text()
            data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
        except (UnicodeDecodeError, json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
            raise CalibrationError(f"{path}: cannot parse calibration file ({exc})") from exc
        return cls.from_dict(data, str(path))


def _matrix(value, shape) -> np.ndarray:
    m = np.asarray(value, dtype=np.float64)
    if m.shape != shape or not np.isfinite(m).all():
        raise ValueError(f"expected a finite {shape} matrix, got shape {m.shape}")
    return m

"""ArUco marker conventions and detection (OpenCV >= 4.7 class API only, works on OpenCV 5).

Conventions (docs/conventions.md, docs/vision.md): each robot carries one DICT_4X4_50
marker of side 0.12 m, marker id = robot id by default; the robot's heading is the
direction from the marker's centre to the midpoint of its top edge (corner 0 → corner 1
in OpenCV's order) plus a per-robot yaw offset. Reference markers 40–43 (side 0.15 m)
lie flat at known pool positions with their top edge towards +y.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np

from .. import fields
from ..fields import PositiveFloat

DEFAULT_REFERENCE_POSITIONS = {40: (-1.9, -1.9), 41: (1.9, -1.9), 42: (1.9, 1.9), 43: (-1.9, 1.9)}


@dataclass(frozen=True)
class MarkerConfig:
    """Which markers exist, their sizes (m) and what they mean."""

    dictionary: int = cv2.aruco.DICT_4X4_50
    robot_marker_side: PositiveFloat = 0.12
    reference_marker_side: PositiveFloat = 0.15
    robot_of_marker: dict[int, int] = field(default_factory=lambda: {i: i for i in range(7)})
    yaw_offset: dict[int, float] = field(default_factory=dict)  # rad, per robot id (default 0)
    reference_positions: dict[int, tuple[float, float]] = field(
        default_factory=lambda: dict(DEFAULT_REFERENCE_POSITIONS))

    def __post_init__(self) -> None:
        fields.check(self, "marker config")
        clash = set(self.robot_of_marker) & set(self.reference_positions)
        if clash:
            raise ValueError(f"marker ids {sorted(clash)} are both robot and reference markers")

    def marker_of_robot(self, robot_id: int) -> int:
        for marker_id, robot in self.robot_of_marker.items():
            if robot == robot_id:
                return marker_id
        raise KeyError(f"robot {robot_id} has no marker in the marker map {self.robot_of_marker}")

    def reference_corners(self, marker_id: int) -> np.ndarray:
        """Pool-frame corners (4, 2) of a reference marker (top edge towards +y)."""
        x, y = self.reference_positions[marker_id]
        return square_corners(np.array([x, y]), np.pi / 2, self.reference_marker_side)


def square_corners(center: np.ndarray, up_angle: float, side: float) -> np.ndarray:
    """Corners (4, 2) in OpenCV order of a square marker lying in the pool plane.

    up_angle: direction (rad, CCW from +x) from the centre to the top-edge midpoint.
    Seen from above, corner 0 is top-left, 1 top-right, 2 bottom-right, 3 bottom-left.
    """
    up = np.array([np.cos(up_angle), np.sin(up_angle)]) * (side / 2)
    right = np.array([up[1], -up[0]])
    return np.asarray(center, dtype=np.float64) + np.stack([up - right, up + right, -up + right, -up - right])


def marker_pose(corners: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre (2,) and top direction (rad) of a marker from its pool-frame corners (4, 2).

    The top direction averages the centre → top-edge-midpoint vector with the
    right-edge direction turned by +90°, which halves the corner-noise in the angle.
    """
    c = np.asarray(corners, dtype=np.float64)
    center = c.mean(axis=0)
    up = (c[0] + c[1] - c[2] - c[3]) / 2
    right = (c[1] + c[2] - c[0] - c[3]) / 2
    v = up + np.array([-right[1], right[0]])
    return center, float(np.arctan2(v[1], v[0]))


@dataclass(frozen=True)
class MarkerSighting:
    """One detected marker: id and sub-pixel image corners (4, 2) in OpenCV order (px)."""

    marker_id: int
    corners: np.ndarray


# White border (px) added around an image, or a region touching the image's edge, before
# detection: a marker whose quiet zone the image edge cuts off (a robot pressed against a
# wall along it) has no white around it there and ArUco would not find it.
BORDER_PAD_PX = 8

CornerRefinement = Literal["subpix", "contour"]  # the names of CORNER_REFINEMENT, as a config field
CORNER_REFINEMENT = {"subpix": cv2.aruco.CORNER_REFINE_SUBPIX, "contour": cv2.aruco.CORNER_REFINE_CONTOUR}

# Deblurring for regions whose marker was not found as they are (dark, noisy, blurred
# footage): smooth σ 1.3 px, then subtract 8× the σ 3 px background (an unsharp mask).
# Chosen by measurement on the dark mock footage (benchmarks/bench_detector.py, docs/vision.md:
# 26 % of sightings found as they are, 98 % sharpened); in good light it finds fewer and
# less accurately, so it is a retry only.
SHARPEN_SIGMA_PX, SHARPEN_BACKGROUND_PX, SHARPEN_AMOUNT = 1.3, 3.0, 8.0
ROI_THRESHOLD_WINDOW_PX = 7  # adaptive-threshold window of a region's first pass


def sharpen(gray: np.ndarray) -> np.ndarray:
    """The unsharp-masked image (see SHARPEN_*)."""
    smooth = cv2.GaussianBlur(gray, (0, 0), SHARPEN_SIGMA_PX)
    background = cv2.GaussianBlur(gray, (0, 0), SHARPEN_BACKGROUND_PX)
    return cv2.addWeighted(smooth, 1 + SHARPEN_AMOUNT, background, -SHARPEN_AMOUNT, 0)


def detector_parameters(corner_refinement: str, min_perimeter_rate: float) -> cv2.aruco.DetectorParameters:
    """ArUco parameters of MarkerDetector (min_perimeter_rate: of the image's larger side)."""
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = CORNER_REFINEMENT[corner_refinement]
    params.cornerRefinementWinSize = 3
    params.relativeCornerRefinmentWinSize = 0.6  # of a marker cell (the default 0.3 is ~1.5 px here)
    params.cornerRefinementMinAccuracy = 0.01
    params.cornerRefinementMaxIterations = 50
    params.minMarkerPerimeterRate = min_perimeter_rate
    # read each cell's bits from its middle 40 % only (default: 74 %), where blurred cell
    # edges bleed in less (benchmarks/bench_detector.py, dark: heading p95 1.77° → 1.56°, as many found)
    params.perspectiveRemoveIgnoredMarginPerCell = 0.3
    return params


class MarkerDetector:
    """ArUco detection with sub-pixel corners, on the whole image or on regions of it.

    corner_refinement: "contour" (lines fitted to the marker's edges and intersected, the
    default: 3–4× more accurate headings of small or blurred markers on the mock) or
    "subpix" (cornerSubPix on the corners).
    """

    def __init__(self, config: MarkerConfig | None = None, corner_refinement: str = "contour"):
        if corner_refinement not in CORNER_REFINEMENT:
            raise ValueError(f"corner_refinement must be one of {sorted(CORNER_REFINEMENT)}, got {corner_refinement!r}")
        self.config = config or MarkerConfig()
        dictionary = cv2.aruco.getPredefinedDictionary(self.config.dictionary)
        # minMarkerPerimeterRate is relative to the larger image side: ~40 px in a full
        # 1920 px frame; a search region is only a few marker sides wide.
        self._full = cv2.aruco.ArucoDetector(dictionary, detector_parameters(corner_refinement, 0.02))
        # A region's first pass thresholds with one window (ArUco's default: 3, 13 and 23 px),
        # a third of the time for the same sightings on the mock (docs/vision.md); the
        # retries of regions whose marker was not found use all three.
        fast = detector_parameters(corner_refinement, 0.2)
        fast.adaptiveThreshWinSizeMin = fast.adaptiveThreshWinSizeMax = ROI_THRESHOLD_WINDOW_PX
        self._roi = cv2.aruco.ArucoDetector(dictionary, fast)
        self._roi_retry = cv2.aruco.ArucoDetector(dictionary, detector_parameters(corner_refinement, 0.2))

    def detect(self, gray: np.ndarray) -> list[MarkerSighting]:
        """All markers in a grayscale image (padded: markers at its edges are found too)."""
        p = BORDER_PAD_PX
        padded = cv2.copyMakeBorder(gray, p, p, p, p, cv2.BORDER_CONSTANT, value=255)
        return self._run(self._full, padded, -p, -p)

    def detect_regions(self, gray: np.ndarray, regions: list[tuple[int, int, int, int]],
                       scale: int = 1, sharpened: bool = False) -> list[MarkerSighting]:
        """Markers inside regions (x0, y0, x1, y1) of a grayscale image; duplicates (same id) merged.

        The first pass (scale 1, not sharpened) thresholds with one window, the retries with
        ArUco's three. scale > 1: each region is enlarged that many times (bicubic) before detection, for
        markers whose cells are too few pixels wide to decode reliably (~2.5 px: about 2 %
        of poses fail at 1×, none of 900 at 2× on the 960x540 mock); corners are mapped back.
        sharpened: each region is deblurred first (`sharpen`), for dark, noisy, blurred footage.
        """
        h, w = gray.shape[:2]
        found: dict[int, MarkerSighting] = {}
        for x0, y0, x1, y1 in regions:
            x0, y0, x1, y1 = max(0, x0), max(0, y0), min(w, x1), min(h, y1)
            if x1 - x0 < 8 or y1 - y0 < 8:
                continue
            crop = gray[y0:y1, x0:x1]
            if sharpened:
                crop = sharpen(crop)
            # pad the sides where the region meets the image's edge (see BORDER_PAD_PX)
            top, left = BORDER_PAD_PX * (y0 == 0), BORDER_PAD_PX * (x0 == 0)
            bottom, right = BORDER_PAD_PX * (y1 == h), BORDER_PAD_PX * (x1 == w)
            if top or left or bottom or right:
                crop = cv2.copyMakeBorder(crop, top, bottom, left, right, cv2.BORDER_CONSTANT, value=255)
            if scale > 1:
                crop = cv2.resize(crop, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
            for s in self._run(self._roi_retry if sharpened or scale > 1 else self._roi, crop, 0, 0):
                # pixel centres: crop pixel i ↔ (i + 0.5) / scale − 0.5 of the padded region
                corners = (s.corners + 0.5) / scale - 0.5 + [x0 - left, y0 - top]
                found.setdefault(s.marker_id, MarkerSighting(s.marker_id, corners))
        return list(found.values())

    @staticmethod
    def _run(detector, gray, x0, y0) -> list[MarkerSighting]:
        corners, ids, _ = detector.detectMarkers(gray)
        if ids is None:
            return []
        offset = np.array([x0, y0], dtype=np.float64)
        return [MarkerSighting(int(i), c.reshape(4, 2).astype(np.float64) + offset)
                for i, c in zip(ids.ravel(), corners)]

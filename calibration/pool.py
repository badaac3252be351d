"""The image → pool mapping from the reference markers (ids 40–43 by default).

The reference markers' corners are detected in the first frames of a fixed camera and
averaged (a marker a robot hides there is searched for in up to `search_frames` frames); after undistortion (when intrinsics are given) they are matched to their
known pool positions. With intrinsics the camera pose is solved (solvePnP, 6 degrees of
freedom, so a misplaced marker shows as a large residual) and the homography is
K·[r1 r2 t]; without, a plain least-squares homography is fitted, which can absorb a
misplaced marker's offset almost entirely (4 marker centres fix its 8 degrees of freedom).
A calibration whose worst marker's RMS corner error exceeds `max_error_px` is refused,
naming the marker that disagrees most with a fit of the other markers.

`check_calibration` checks a calibration against a video before tracking it: where the
reference markers are seen against where the calibration puts them. A calibration from
another camera (or a camera that has moved) with the same image size is refused.
"""

from __future__ import annotations

from collections import defaultdict
from itertools import islice
from typing import Iterable

import cv2
import numpy as np

from sharkswarm.vision.frames import Frame, to_gray
from sharkswarm.vision.markers import MarkerConfig, MarkerDetector

from .camera_calibration import Calibration, CalibrationError, Intrinsics, PoolMapping

DEFAULT_MAX_ERROR_PX = 1.5
DEFAULT_SEARCH_FRAMES = 300  # frames searched for a reference marker not seen in the first ones
DEFAULT_CHECK_ERROR_PX = 3.0  # a video's reference markers this far (RMS) from the calibration's: refused
CHECK_FRAMES = 10


def _seen_references(frames: Iterable[Frame], markers: MarkerConfig, n_frames: int, search_frames: int):
    """Image corners of each reference marker seen: every sighting in the first `n_frames`
    frames, then on (up to `search_frames` frames in all) until every marker was seen once.
    Returns ({marker id: list of (4, 2) corners}, image size or None, frames read)."""
    # cornerSubPix: the contour refinement fits straight edges, which lens distortion bends
    # (the reference markers are large and near the image's edges: 0.96 px RMS vs 0.27 px)
    detector = MarkerDetector(markers, corner_refinement="subpix")
    seen = defaultdict(list)
    size, read = None, 0
    for frame in islice(frames, max(n_frames, search_frames)):
        if read >= n_frames and len(seen) == len(markers.reference_positions):
            break
        if size is not None and frame.size != size:
            raise CalibrationError(f"frame {frame.index} is {frame.size[0]}x{frame.size[1]} px, "
                                   f"earlier frames {size[0]}x{size[1]} px")
        size, read = frame.size, read + 1
        for s in detector.detect(to_gray(frame.image)):
            if s.marker_id in markers.reference_positions:
                seen[s.marker_id].append(s.corners)
    return seen, size, read


def reference_sightings(frames: Iterable[Frame], markers: MarkerConfig, n_frames: int,
                        search_frames: int = DEFAULT_SEARCH_FRAMES):
    """Mean image corners (4, 2) of each reference marker, and the image size.

    Averaged over the first `n_frames` frames; a marker not seen there (a robot over it)
    is searched for in the following frames, up to `search_frames` frames in all.
    """
    seen, size, read = _seen_references(frames, markers, n_frames, search_frames)
    if size is None:
        raise CalibrationError("no frames to calibrate the pool from")
    expected = sorted(markers.reference_positions)
    if not seen:
        raise CalibrationError(f"no reference markers (ids {expected}) in view in the first {read} frames")
    missing = [m for m in expected if m not in seen]
    if missing:
        raise CalibrationError(f"reference marker(s) {missing} not seen in {read} frames "
                               f"(seen: {sorted(seen)}); all of {expected} must be in view")
    return {m: np.mean(c, axis=0) for m, c in sorted(seen.items())}, size


def check_calibration(frames: Iterable[Frame], calibration: Calibration, markers: MarkerConfig | None = None,
                      n_frames: int = CHECK_FRAMES, max_error_px: float = DEFAULT_CHECK_ERROR_PX,
                      what: str = "the video") -> dict[int, float]:
    """RMS corner error (px) per reference marker seen in the first frames under `calibration`.

    Raises CalibrationError when the worst marker is more than `max_error_px` from where the
    calibration puts it (a calibration from another camera, or the camera has moved), or
    when no reference marker is in view to check against.
    """
    markers = markers or MarkerConfig()
    seen, size, read = _seen_references(frames, markers, n_frames, n_frames)
    if size is None:
        raise CalibrationError(f"{what} has no frames to check the calibration against")
    calibration.check_image_size(size)
    if not seen:
        raise CalibrationError(f"cannot check the calibration against {what}: no reference markers "
                               f"(ids {sorted(markers.reference_positions)}) in its first {read} frames")
    errors = {}
    for m, corners in sorted(seen.items()):
        expected = calibration.pool_to_image(markers.reference_corners(m))
        errors[m] = float(np.sqrt(np.mean(np.sum((np.mean(corners, axis=0) - expected) ** 2, axis=1))))
    worst = max(errors, key=errors.get)
    if errors[worst] > max_error_px:
        raise CalibrationError(
            f"the calibration does not fit {what}: reference marker {worst} is seen {errors[worst]:.1f} px (RMS) from "
            f"where the calibration puts it (threshold {max_error_px} px) — a calibration from another camera, or "
            "the camera has moved; errors per marker (px): " + ", ".join(f"{m}: {e:.1f}" for m, e in errors.items()))
    return errors


def fit_pool_mapping(image_corners: dict[int, np.ndarray], markers: MarkerConfig,
                     intrinsics: Intrinsics | None) -> PoolMapping:
    """Fit the mapping from undistorted reference-marker corners; errors per marker, no threshold."""
    ids = sorted(image_corners)
    pool_pts = np.concatenate([markers.reference_corners(m) for m in ids])
    img = np.concatenate([image_corners[m] for m in ids])
    img = img if intrinsics is None else intrinsics.undistort(img)
    if intrinsics is not None:
        k = intrinsics.camera_matrix
        obj = np.column_stack([pool_pts, np.zeros(len(pool_pts))])
        ok, rvec, tvec = cv2.solvePnP(obj, img, k, None, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            raise CalibrationError("solvePnP failed on the reference markers")
        r = cv2.Rodrigues(rvec)[0]
        to_image = k @ np.column_stack([r[:, 0], r[:, 1], tvec.ravel()])
        homography = np.linalg.inv(to_image)
    else:
        homography, _ = cv2.findHomography(img, pool_pts, 0)
        if homography is None:
            raise CalibrationError("cannot fit a homography to the reference markers (degenerate layout)")
        to_image = np.linalg.inv(homography)
    homography = homography / homography[2, 2]
    projected = cv2.perspectiveTransform(pool_pts[None], to_image)[0]
    err_px = np.linalg.norm(projected - img, axis=1).reshape(len(ids), 4)
    err_m = np.linalg.norm(cv2.perspectiveTransform(img[None], homography)[0] - pool_pts, axis=1)
    per_marker = {m: float(np.sqrt(np.mean(e ** 2))) for m, e in zip(ids, err_px)}
    return PoolMapping(homography, per_marker, float(np.sqrt(np.mean(err_px ** 2))), float(np.sqrt(np.mean(err_m ** 2))))


def calibrate_pool(frames: Iterable[Frame], markers: MarkerConfig | None = None,
                   intrinsics: Intrinsics | None = None, n_frames: int = 10,
                   max_error_px: float = DEFAULT_MAX_ERROR_PX, image_size: tuple[int, int] | None = None,
                   search_frames: int = DEFAULT_SEARCH_FRAMES) -> Calibration:
    """A calibration with the pool mapping seen in the first `n_frames` frames (a hidden
    reference marker searched for in up to `search_frames`).

    Raises CalibrationError when reference markers are missing, when the frames' size is
    not `image_size` (the intrinsics' image size), or when a marker's error exceeds
    `max_error_px`, naming that marker.
    """
    markers = markers or MarkerConfig()
    corners, size = reference_sightings(frames, markers, n_frames, search_frames)
    if image_size is not None and tuple(image_size) != size:
        raise CalibrationError(f"frames are {size[0]}x{size[1]} px but the intrinsics were made for "
                               f"{image_size[0]}x{image_size[1]} px images")
    mapping = fit_pool_mapping(corners, markers, intrinsics)
    errors = mapping.marker_errors_px
    if max(errors.values()) > max_error_px:
        culprit, rest = _culprit(corners, markers, intrinsics)
        raise CalibrationError(
            f"pool calibration refused: reference marker {culprit} is off (RMS error {errors[culprit]:.2f} px; without "
            f"it the others agree to {rest:.2f} px; threshold {max_error_px} px); check that it lies at "
            f"{markers.reference_positions[culprit]} m with its top edge towards +y. Errors per marker (px): "
            + ", ".join(f"{m}: {e:.2f}" for m, e in errors.items()))
    return Calibration(size, intrinsics, mapping)


def _culprit(corners: dict[int, np.ndarray], markers: MarkerConfig, intrinsics: Intrinsics | None) -> tuple[int, float]:
    """The marker without which the other markers agree best, and their RMS error (px) then.

    A least-squares fit spreads one misplaced marker's offset over all markers; fitting
    the others without each marker in turn isolates it.
    """
    rest = {m: fit_pool_mapping({k: v for k, v in corners.items() if k != m}, markers, intrinsics).rms_error_px
            for m in corners}
    culprit = min(rest, key=rest.get)
    return culprit, rest[culprit]

"""Marker detector settings compared on mock footage: sightings found and their accuracy.

The measurement behind vision/markers.py's settings (docs/vision.md, "Bad light"). For one
condition of benchmarks/bench_vision.py, every un-glared robot marker of every frame is
detected (a) in the full frame and (b) in a search region around its true pose (the
tracker's region: marker half-diagonal + 0.12 m), with each variant below; reported: the
fraction found, the heading and position errors of what was found (pool frame, with the
footage's calibration), and the CPU time per frame (`time.process_time`, so that other
jobs on the machine count less).

    OMP_NUM_THREADS=1 python benchmarks/bench_detector.py [--condition dark] [--frames 40] [--robots 4]
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from sharkswarm.sim.motion import wrap_angle
from bench_vision import CONDITIONS, calibrate, footage_camera, trajectory
from sharkswarm.vision.frames import to_gray
from sharkswarm.vision.markers import ROI_THRESHOLD_WINDOW_PX, detector_parameters, marker_pose, sharpen


def aruco(refine: str = "contour", **settings) -> cv2.aruco.ArucoDetector:
    """An ArucoDetector with MarkerDetector's parameters for regions, changed by `settings`."""
    params = detector_parameters(refine, 0.2)
    for name, value in settings.items():
        setattr(params, name, value)
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), params)


def same(image):
    return image


CLAHE = cv2.createCLAHE(2.0, (8, 8))
ONE_WINDOW = {"adaptiveThreshWinSizeMin": ROI_THRESHOLD_WINDOW_PX, "adaptiveThreshWinSizeMax": ROI_THRESHOLD_WINDOW_PX}
DEFAULT_MARGIN = {"perspectiveRemoveIgnoredMarginPerCell": 0.13}  # ArUco's default
FULL_FRAME = {  # name: (preprocessing, detector); minMarkerPerimeterRate as the tracker's full search
    "ArUco defaults (subpix)": (same, lambda: aruco("subpix", minMarkerPerimeterRate=0.02, **DEFAULT_MARGIN)),
    "contour": (same, lambda: aruco(minMarkerPerimeterRate=0.02, **DEFAULT_MARGIN)),
    "contour, windows 7–33": (same, lambda: aruco(minMarkerPerimeterRate=0.02, adaptiveThreshWinSizeMin=7,
                                                  adaptiveThreshWinSizeMax=33, **DEFAULT_MARGIN)),
    "contour, threshold constant 3": (same, lambda: aruco(minMarkerPerimeterRate=0.02, adaptiveThreshConstant=3,
                                                          **DEFAULT_MARGIN)),
    "contour, min-max normalised": (lambda g: cv2.normalize(g, None, 0, 255, cv2.NORM_MINMAX),
                                    lambda: aruco(minMarkerPerimeterRate=0.02, **DEFAULT_MARGIN)),
    "contour, CLAHE": (CLAHE.apply, lambda: aruco(minMarkerPerimeterRate=0.02, **DEFAULT_MARGIN)),
    "contour, cell margin 0.3 (shipped)": (same, lambda: aruco(minMarkerPerimeterRate=0.02)),
}
REGION = {  # name: (preprocessing, detector, scale)
    "first pass: one 7 px window (shipped)": (same, lambda: aruco(**ONE_WINDOW), 1),
    "three windows 3/13/23": (same, lambda: aruco(), 1),
    "subpix, three windows": (same, lambda: aruco("subpix"), 1),
    "deblurred, three windows (shipped retry)": (sharpen, lambda: aruco(), 1),
    "deblurred, one 7 px window": (sharpen, lambda: aruco(**ONE_WINDOW), 1),
    "2× bicubic, three windows (shipped retry)": (same, lambda: aruco(), 2),
}


def footage(condition: str, n_frames: int, n_robots: int, seed: int):
    truth = trajectory(n_robots, n_frames, 30.0, seed)
    camera = footage_camera(truth, 30.0, seed, *CONDITIONS[condition])
    calibration = calibrate(camera)
    frames = []
    for _ in range(n_frames):
        gray = to_gray(camera.read().image)
        frames.append((gray, [p for p in camera.last_poses if p.robot_id not in camera.last_glared]))
    return frames, calibration


def measure(frames, calibration, detections) -> dict:
    """detections(gray, pose) -> [(marker id, corners)] per un-glared robot; the statistics."""
    found = total = 0
    heading, position, cpu = [], [], 0.0
    for gray, poses in frames:
        for pose in poses:
            total += 1
            t0 = time.process_time()
            hits = [c for i, c in detections(gray, pose) if i == pose.robot_id]
            cpu += time.process_time() - t0
            if hits:
                found += 1
                center, up = marker_pose(calibration.image_to_pool(hits[0]))
                heading.append(np.degrees(abs(wrap_angle(up - pose.heading))))
                position.append(np.hypot(center[0] - pose.x, center[1] - pose.y))
    h, p = np.array(heading), np.array(position)
    return {"found": found / total, "heading_rmse_deg": float(np.sqrt(np.mean(h ** 2))) if found else np.nan,
            "heading_p95_deg": float(np.percentile(h, 95)) if found else np.nan,
            "position_rmse_mm": 1000 * float(np.sqrt(np.mean(p ** 2))) if found else np.nan,
            "cpu_ms_per_frame": 1000 * cpu / len(frames)}


def full_frame(pre, detector):
    cache = {}

    def detections(gray, pose):
        if id(gray) not in cache:  # one detection per frame, shared by its robots
            corners, ids, _ = detector.detectMarkers(pre(gray))
            cache.clear()
            cache[id(gray)] = [] if ids is None else [(int(i), c.reshape(4, 2).astype(np.float64))
                                                      for i, c in zip(ids.ravel(), corners)]
        return cache[id(gray)]
    return detections


def region(pre, detector, scale, calibration):
    def detections(gray, pose):
        r = 0.12 / np.sqrt(2) + 0.12
        box = calibration.pool_to_image(np.array([[pose.x + sx * r, pose.y + sy * r] for sx in (-1, 1) for sy in (-1, 1)]))
        (x0, y0), (x1, y1) = np.maximum(np.floor(box.min(0)).astype(int), 0), np.ceil(box.max(0)).astype(int) + 1
        crop = pre(gray[y0:y1, x0:x1])
        if scale > 1:
            crop = cv2.resize(crop, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
        corners, ids, _ = detector.detectMarkers(crop)
        return [] if ids is None else [(int(i), (c.reshape(4, 2).astype(np.float64) + 0.5) / scale - 0.5 + [x0, y0])
                                       for i, c in zip(ids.ravel(), corners)]
    return detections


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--condition", choices=list(CONDITIONS), default="dark")
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--robots", type=int, default=4)
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args()
    frames, calibration = footage(args.condition, args.frames, args.robots, args.seed)
    print(f"# {args.condition}: {args.frames} frames, {args.robots} robots, seed {args.seed}")
    variants = [(f"full frame, {name}", full_frame(pre, make())) for name, (pre, make) in FULL_FRAME.items()]
    variants += [(f"region, {name}", region(pre, make(), scale, calibration)) for name, (pre, make, scale) in REGION.items()]
    for name, detections in variants:
        r = measure(frames, calibration, detections)
        print(f"{name:52s} found {r['found']:.3f}  heading RMSE {r['heading_rmse_deg']:.2f}° p95 "
              f"{r['heading_p95_deg']:.2f}°  position RMSE {r['position_rmse_mm']:.2f} mm  "
              f"{r['cpu_ms_per_frame']:.2f} ms CPU/frame", flush=True)


if __name__ == "__main__":
    main()

"""Vision benchmarks: tracking accuracy and per-stage speed on mock-camera footage.

Accuracy: 3 sharks (2 pursuers + evader of the sim PoolWorld, swimming on smooth random
CPG commands) over 300 frames at 1920x1080, 30 fps, with sensor noise, blur, a 6° camera
tilt, a lighting gradient and glare hiding 5 % of marker sightings. The pool calibration
is made from the footage's first frames (reference markers 40–43) with the rig's
intrinsics. Reports position RMSE, heading RMSE, coverage of (frame, robot) pairs,
identity switches and ghost tracks.

Speed: 6 robots at 1920x1080; the footage is written to an MJPG video and read back, and
each frame is timed per stage: decode (VideoCapture.read + grayscale), detect (markers),
track (pool mapping + filters). One core: run with `taskset -c 0` and OMP_NUM_THREADS=1.

    OMP_NUM_THREADS=1 taskset -c 0 python tools/bench_vision.py [--frames 300] [--speed-frames 300]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from datetime import date
from pathlib import Path

import cv2
import numpy as np

from sharkswarm.calibration import Intrinsics
from sharkswarm.calibration.pool import calibrate_pool
from sharkswarm.sim.motion import wrap_angle
from sharkswarm.sim.world import PoolWorld, WorldConfig
from sharkswarm.vision.frames import VideoSource, to_gray
from sharkswarm.vision.mock_camera import CameraRig, MockCamera, RobotPose, world_poses
from sharkswarm.vision.tracker import COASTING, TRACKING, Tracker, TrackerConfig


def trajectory(n_robots: int, n_frames: int, fps: float, seed: int) -> list[list[RobotPose]]:
    """Poses per frame of robots of a PoolWorld driven by smooth random CPG commands."""
    world = PoolWorld(WorldConfig(n_pursuers=n_robots - 1, min_start_distance=0.5), batch_size=1)
    world.reset(seeds=[seed])
    rng = np.random.default_rng(seed)
    phase, rate = rng.uniform(0, 2 * np.pi, n_robots), rng.uniform(0.3, 0.8, n_robots)
    poses = []
    for k in range(n_frames):
        poses.append(world_poses(world))
        t = k / fps
        commands = np.stack([np.full(n_robots, 1.6), 0.4 * np.sin(rate * t + phase)], axis=-1)[None]
        world.advance(commands, 1.0 / fps, substeps=1)
    return poses


def footage_camera(poses: list[list[RobotPose]], fps: float, seed: int) -> MockCamera:
    return MockCamera(lambda t: poses[int(round(t * fps))], CameraRig(tilt_deg=6.0), fps=fps,
                      noise_std=4.0, blur_sigma_px=0.8, lighting_gradient=0.3, glare_probability=0.05, seed=seed)


def calibrate(camera: MockCamera, fps: float):
    rig = camera.rig
    intrinsics = Intrinsics(rig.K, rig.distortion)
    still = MockCamera(lambda t: [], rig, fps=fps, noise_std=camera.noise_std, blur_sigma_px=camera.blur_sigma_px,
                       lighting_gradient=camera.lighting_gradient, seed=camera.seed + 1)
    return calibrate_pool((still.read() for _ in range(10)), intrinsics=intrinsics)


def accuracy(n_frames: int = 300, fps: float = 30.0, seed: int = 3) -> dict:
    """Track mock footage of 3 sharks and compare with the true poses."""
    truth = trajectory(3, n_frames, fps, seed)
    camera = footage_camera(truth, fps, seed)
    tracker = Tracker(calibrate(camera, fps), TrackerConfig())
    pos_err, head_err, covered, switches, ghosts, glared = [], [], 0, 0, set(), 0
    for k in range(n_frames):
        frame = camera.read()
        glared += len(camera.last_glared)
        true = {p.robot_id: p for p in truth[k]}
        for tr in tracker.update(frame):
            if tr.status not in (TRACKING, COASTING):
                continue
            if tr.robot_id not in true:
                ghosts.add(tr.robot_id)
                continue
            covered += 1
            p = true[tr.robot_id]
            pos_err.append(np.hypot(tr.x - p.x, tr.y - p.y))
            head_err.append(float(wrap_angle(tr.heading - p.heading)))
            nearest = min(true.values(), key=lambda q: np.hypot(tr.x - q.x, tr.y - q.y))
            switches += nearest.robot_id != tr.robot_id
    pos_err, head_err = np.array(pos_err), np.array(head_err)
    return {"frames": n_frames, "robots": 3, "glared_sightings": glared,
            "glared_fraction": glared / (3 * n_frames),
            "position_rmse_m": float(np.sqrt(np.mean(pos_err ** 2))), "position_max_m": float(pos_err.max()),
            "heading_rmse_deg": float(np.degrees(np.sqrt(np.mean(head_err ** 2)))),
            "coverage": covered / (3 * n_frames), "identity_switches": int(switches), "ghost_tracks": len(ghosts),
            "missed_sightings_fraction": 1 - tracker.stats.sightings / (3 * n_frames),
            "rejected": tracker.stats.rejected, "full_searches": tracker.stats.full_searches,
            "unknown_markers": sum(tracker.stats.unknown_markers.values())}


def speed(n_frames: int = 300, fps: float = 30.0, seed: int = 5) -> dict:
    """Per-stage times (ms) on 6-robot 1920x1080 footage decoded from an MJPG file."""
    truth = trajectory(6, n_frames, fps, seed)
    camera = footage_camera(truth, fps, seed)
    calibration = calibrate(camera, fps)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "footage.avi"
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, camera.image_size)
        for _ in range(n_frames):
            writer.write(camera.read().image)
        writer.release()
        tracker = Tracker(calibration, TrackerConfig())
        source = VideoSource(path)
        stages = {"decode": [], "detect": [], "track": []}
        clock = time.perf_counter
        while True:
            t0 = clock()
            frame = source.read()
            if frame is None:
                break
            gray = to_gray(frame.image)
            t1 = clock()
            tracker.predict(frame)
            t2 = clock()
            sightings = tracker.detect(gray, frame.index)
            t3 = clock()
            tracker.correct(frame, sightings)
            t4 = clock()
            stages["decode"].append(t1 - t0)
            stages["detect"].append(t3 - t2)
            stages["track"].append((t2 - t1) + (t4 - t3))
        source.close()
    ms = {k: np.array(v) * 1000 for k, v in stages.items()}
    detect_track = ms["detect"] + ms["track"]
    return {"frames": len(ms["decode"]), "robots": 6,
            **{f"{k}_p50_ms": float(np.median(v)) for k, v in ms.items()},
            **{f"{k}_p95_ms": float(np.percentile(v, 95)) for k, v in ms.items()},
            "detect_track_p50_ms": float(np.median(detect_track)),
            "detect_track_p95_ms": float(np.percentile(detect_track, 95)),
            "full_searches": tracker.stats.full_searches}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--speed-frames", type=int, default=300)
    args = parser.parse_args()
    print(f"# {date.today()} on {platform.processor() or platform.machine()}, {platform.python_version()}, "
          f"OpenCV {cv2.__version__}, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}, "
          f"affinity {sorted(os.sched_getaffinity(0))}")
    for name, result in (("accuracy", accuracy(args.frames)), ("speed", speed(args.speed_frames))):
        print(name)
        for key, value in result.items():
            print(f"  {key}: {value:.4g}" if isinstance(value, float) else f"  {key}: {value}")


if __name__ == "__main__":
    main()

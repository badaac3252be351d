"""Vision benchmarks: tracking accuracy per condition and per-stage speed on mock-camera footage.

Footage: robot sharks driven through the simulator's motion model (sim/motion.py, the
pursuer and evader profiles, walls included) on random CPG commands held 0.5–1.5 s: tail
beat 0, a quarter of or the full max_frequency, offset −max, 0 or +max (turns at the
profile's 0.8 rad/s limit, also nearly stopped); every robot starts 0.6 m from a wall
heading at it, so each one meets the walls and turns off them. The mock camera swings
each head ±20° at the profile's highest CPG frequency (TailBeat; the truth is the head's
instantaneous yaw). Conditions (1920×1080, 30 fps, noise σ 3 DN, blur 0.8 px, lighting
gradient ±15 %, glare hiding 5 % of sightings, 8° tilt unless stated):

    swing+walls, dropouts 30 %, tilt 18°, distortion, all (30 % + 18° + distortion),
    dark (gain 0.45, noise σ 12, blur 2 px)

The pool calibration is made from the condition's footage without robots (reference
markers 40–43) with the rig's intrinsics. Reports heading RMSE and p95, position RMSE,
coverage of (frame, robot) pairs, identity switches and ghost tracks.

Speed: 6 robots at 1920×1080 (the swing-and-walls footage); written to an MJPG video and
read back, each frame timed per stage: decode (VideoCapture.read + grayscale), detect
(markers), track (pool mapping + filters), and, as a yardstick measured on the same frames
in the same run, one plain full-frame `detectMarkers` with ArUco's default parameters.
Each stage by the wall clock and by the process's CPU time (`time.process_time`: on a
shared machine the wall clock also counts the time other jobs held the core). One core:
run with `taskset -c 0` and OMP_NUM_THREADS=1.

    OMP_NUM_THREADS=1 taskset -c 0 python benchmarks/bench_vision.py [--frames 300] [--robots 4]
        [--conditions NAME ...] [--speed-frames 300] [--no-speed]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from sharkswarm.calibration import Intrinsics
from sharkswarm.calibration.pool import calibrate_pool
from sharkswarm.sim.motion import (EVADER_PROFILE, PURSUER_PROFILE, ProfileArrays, command_targets,
                                   integrate_substep, lag_decay, wrap_angle)
from sharkswarm.vision.frames import VideoSource, to_gray
from sharkswarm.vision.markers import MarkerConfig
from sharkswarm.hil.camera import CameraRig, MockCamera, RobotPose, TailBeat
from sharkswarm.vision.tracker import COASTING, TRACKING, Tracker, TrackerConfig

HALF = 2.0
DISTORTION = (-0.12, 0.03, 0.0, 0.0, 0.0)
BASE = dict(noise_std=3.0, blur_sigma_px=0.8, lighting_gradient=0.3, glare_probability=0.05)
CONDITIONS = {
    "swing+walls": ({}, {}),
    "dropouts 30 %": ({"glare_probability": 0.3}, {}),
    "tilt 18°": ({}, {"tilt_deg": 18.0}),
    "distortion": ({}, {"dist_coeffs": DISTORTION}),
    "all": ({"glare_probability": 0.3}, {"tilt_deg": 18.0, "dist_coeffs": DISTORTION}),
    "dark": ({"gain": 0.45, "noise_std": 12.0, "blur_sigma_px": 2.0}, {}),
}


def trajectory(n_robots: int, n_frames: int, fps: float, seed: int) -> list[list[RobotPose]]:
    """Body poses per frame of robots under the simulator's motion model and random held commands."""
    rng = np.random.default_rng(seed)
    profiles = [PURSUER_PROFILE] * (n_robots - 1) + [EVADER_PROFILE]
    prof = ProfileArrays.stack(profiles, batch_size=1)
    angle = 2 * np.pi * (np.arange(n_robots) + rng.uniform(0, 1)) / n_robots
    out = np.stack([np.cos(angle), np.sin(angle)], -1)
    # 0.6 m from the wall the robot faces (the wall its outward direction meets first)
    pos = (out * (HALF - 0.6) / np.abs(out).max(axis=1, keepdims=True))[None]
    heading = angle[None] + rng.normal(0, 0.3, n_robots)
    speed, yaw_rate = np.zeros((1, n_robots)), np.zeros((1, n_robots))
    freq = np.array([p.max_frequency for p in profiles])
    offset = np.array([p.max_offset for p in profiles])
    hold = np.zeros(n_robots)
    command = np.zeros((1, n_robots, 2))
    h, substeps = 1.0 / fps, 4
    decay = lag_decay(prof, h / substeps)
    poses = []
    for _ in range(n_frames):
        poses.append([RobotPose(i, float(pos[0, i, 0]), float(pos[0, i, 1]), float(wrap_angle(heading[0, i])))
                      for i in range(n_robots)])
        for i in np.flatnonzero(hold <= 0):
            command[0, i] = rng.choice([0.0, 0.25, 1.0], p=[0.3, 0.2, 0.5]) * freq[i], rng.choice([-1, 0, 1]) * offset[i]
            hold[i] = rng.uniform(0.5, 1.5)
        hold -= h
        v_target, r_target = command_targets(command, prof)
        for _ in range(substeps):
            pos, heading, speed, yaw_rate, _ = integrate_substep(pos, heading, speed, yaw_rate, v_target, r_target,
                                                                 decay, prof, h / substeps, HALF)
    return poses


def footage_camera(poses: list[list[RobotPose]], fps: float, seed: int, camera: dict, rig: dict) -> MockCamera:
    markers = MarkerConfig(robot_of_marker={i: i for i in range(len(poses[0]))})
    return MockCamera(lambda t: poses[int(round(t * fps))], CameraRig(**{"tilt_deg": 8.0, **rig}), markers=markers,
                      fps=fps, seed=seed, tail_beat=TailBeat(20.0, PURSUER_PROFILE.max_frequency),
                      **{**BASE, **camera})


def calibrate(camera: MockCamera):
    rig = camera.rig
    still = MockCamera(lambda t: [], rig, fps=camera.fps, noise_std=camera.noise_std, blur_sigma_px=camera.blur_sigma_px,
                       lighting_gradient=camera.lighting_gradient, gain=camera.gain, seed=camera.seed + 1)
    return calibrate_pool((still.read() for _ in range(10)), intrinsics=Intrinsics(rig.K, rig.distortion))


def accuracy(condition: str, n_frames: int = 300, n_robots: int = 4, fps: float = 30.0, seed: int = 3,
             config: TrackerConfig | None = None) -> dict:
    """Track one condition's footage and compare every frame with the true head poses."""
    truth = trajectory(n_robots, n_frames, fps, seed)
    camera = footage_camera(truth, fps, seed, *CONDITIONS[condition])
    tracker = Tracker(calibrate(camera), config or TrackerConfig(), camera.markers)
    pos_err, head_err, covered, switches, ghosts, glared, at_wall = [], [], 0, 0, set(), 0, 0
    for _ in range(n_frames):
        frame = camera.read()
        glared += len(camera.last_glared)
        true = {p.robot_id: p for p in camera.last_poses}
        at_wall += sum(max(abs(p.x), abs(p.y)) >= HALF - 1e-9 for p in camera.last_poses)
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
    pos_err, head_err = np.array(pos_err), np.degrees(np.abs(head_err))
    pairs = n_robots * n_frames
    return {"frames": n_frames, "robots": n_robots, "glared_fraction": glared / pairs, "at_wall_fraction": at_wall / pairs,
            "heading_rmse_deg": float(np.sqrt(np.mean(head_err ** 2))), "heading_p95_deg": float(np.percentile(head_err, 95)),
            "heading_max_deg": float(head_err.max()),
            "position_rmse_m": float(np.sqrt(np.mean(pos_err ** 2))), "position_max_m": float(pos_err.max()),
            "coverage": covered / pairs, "identity_switches": int(switches), "ghost_tracks": len(ghosts),
            "missed_sightings_fraction": 1 - tracker.stats.sightings / pairs,
            "rejected": tracker.stats.rejected, "reacquired": tracker.stats.reacquired,
            "full_searches": tracker.stats.full_searches}


def speed(n_frames: int = 300, fps: float = 30.0, seed: int = 5) -> dict:
    """Per-stage times (ms) on 6-robot 1920x1080 footage decoded from an MJPG file."""
    truth = trajectory(6, n_frames, fps, seed)
    camera = footage_camera(truth, fps, seed, *CONDITIONS["swing+walls"])
    calibration = calibrate(camera)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "footage.avi"
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, camera.image_size)
        for _ in range(n_frames):
            writer.write(camera.read().image)
        writer.release()
        tracker = Tracker(calibration, TrackerConfig(), camera.markers)
        plain = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(camera.markers.dictionary))
        source = VideoSource(path)
        wall, cpu = {}, {}  # stage → per-frame seconds, by the wall clock and by this process's CPU time
        while True:
            marks = [(time.perf_counter(), time.process_time())]
            frame = source.read()
            if frame is None:
                break
            gray = to_gray(frame.image)
            marks.append((time.perf_counter(), time.process_time()))
            tracker.predict(frame)
            marks.append((time.perf_counter(), time.process_time()))
            sightings = tracker.detect(gray, frame.index)
            marks.append((time.perf_counter(), time.process_time()))
            tracker.correct(frame, sightings)
            marks.append((time.perf_counter(), time.process_time()))
            plain.detectMarkers(gray)
            marks.append((time.perf_counter(), time.process_time()))
            for clock, out in ((0, wall), (1, cpu)):
                d = np.diff([m[clock] for m in marks]) * 1000
                for stage, ms in (("decode", d[0]), ("detect", d[2]), ("track", d[1] + d[3]),
                                  ("detect_track", d[1] + d[2] + d[3]), ("plain_detect", d[4])):
                    out.setdefault(stage, []).append(ms)
        source.close()
    result = {"frames": len(wall["decode"]), "robots": 6, "full_searches": tracker.stats.full_searches}
    for suffix, ms in (("", wall), ("_cpu", cpu)):
        result.update({f"{k}{suffix}_p50_ms": float(np.median(v)) for k, v in ms.items()})
        result.update({f"{k}{suffix}_p95_ms": float(np.percentile(v, 95)) for k, v in ms.items()})
        result[f"detect_track_over_plain{suffix}_p50"] = float(np.median(ms["detect_track"]) / np.median(ms["plain_detect"]))
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--robots", type=int, default=4)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--conditions", nargs="*", choices=list(CONDITIONS), default=list(CONDITIONS))
    parser.add_argument("--speed-frames", type=int, default=300)
    parser.add_argument("--no-speed", action="store_true")
    parser.add_argument("--corner-refinement", choices=["subpix", "contour"], default=TrackerConfig.corner_refinement)
    args = parser.parse_args()
    print(f"# {platform.processor() or platform.machine()}, {platform.python_version()}, "
          f"OpenCV {cv2.__version__}, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}, "
          f"affinity {sorted(os.sched_getaffinity(0))}")
    config = TrackerConfig(corner_refinement=args.corner_refinement)
    runs = [(c, lambda c=c: accuracy(c, args.frames, args.robots, seed=args.seed, config=config))
            for c in args.conditions]
    if not args.no_speed:
        runs.append(("speed", lambda: speed(args.speed_frames)))
    for name, run in runs:
        result = run()
        print(name + ": " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                      for k, v in result.items()), flush=True)


if __name__ == "__main__":
    main()

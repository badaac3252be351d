"""How far the mock pool's published tracks are from the simulator's poses: the tracker degradation profile.

    python benchmarks/measure_tracker.py [--episodes 10] [--pursuers 2] [--seed 0] [--out runs/tracker-measure]

Runs `shark-runtime run --mock --episodes N --out OUT` (the same run loop: mock camera, real
tracker, agents, mock radio), with the simulated world's pose of every robot noted at each
camera frame, then reads the Tracks the tracker published from OUT/bus.mcap and compares them
frame by frame: position error (std per axis), heading error (std), velocity error, the share of
robot-frames not measured in that frame (coasting or missing: dropout), and the lag, in frames,
at which the tracks best match the poses (latency); the command path adds none in the mock's
lockstep (a tick's commands reach the firmware before the world advances past the frame they
were computed on). Prints the figures and writes them to OUT/tracker_error.json; the defaults of
sim/tracker_noise.py TrackerNoise are these figures (docs/evaluation.md).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sharkswarm.runtime.config import mock_config
from sharkswarm.runtime.run.episodes import Run
from sharkswarm.runtime.record.recording import read_messages
from sharkswarm.comms import schemas
from sharkswarm.sim.motion import wrap_angle

MAX_LAG_FRAMES = 4


def record_truth(run: Run, truth: dict) -> None:
    """Note the world's poses (and the episode) at each frame's time: a frame hook runs just before the frame
    is rendered."""
    s = run.pool.world.state
    truth[round(run.pool.time, 6)] = (s.pos[0].copy(), s.heading[0].copy(), s.vel[0].copy(), len(run.results))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--pursuers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/tracker-measure")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    config = mock_config(args.pursuers, run={"seed": args.seed})
    truth: dict = {}
    with Run(config, out, print_fn=print) as run:
        run.frame_hooks.append(lambda r: record_truth(r, truth))
        run.run(args.episodes)
        dt = run.dt
    n_robots = args.pursuers + 1
    rows = []  # (stamp, robot, measured, dx, dy, dheading, dvx, dvy)
    stamps = sorted(truth)
    for _, msg in read_messages(out / "bus.mcap"):
        if not isinstance(msg, schemas.Tracks):
            continue
        stamp = round(msg.stamp, 6)
        if stamp not in truth:
            continue
        pos, heading, vel, _ = truth[stamp]
        seen = {r.robot_id: r for r in msg.robots}
        for i in range(n_robots):
            r = seen.get(i)
            if r is None:
                rows.append((stamp, i, False, np.nan, np.nan, np.nan, np.nan, np.nan))
                continue
            rows.append((stamp, i, r.measured, r.x - pos[i, 0], r.y - pos[i, 1],
                         float(wrap_angle(r.heading - heading[i])), r.vx - vel[i, 0], r.vy - vel[i, 1]))
    table = np.array([row[1:] for row in rows], dtype=float)
    measured = table[:, 1] == 1
    err = table[measured]
    frame_period = 1.0 / config.camera.fps
    lag_rms = {}
    index = {s: k for k, s in enumerate(stamps)}
    track_at = {(row[0], row[1]): row for row in rows if row[2]}
    for lag in range(-MAX_LAG_FRAMES, MAX_LAG_FRAMES + 1):
        sq = []
        for (stamp, i), row in track_at.items():
            k = index[stamp] - lag
            if 0 <= k < len(stamps) and truth[stamps[k]][3] == truth[stamp][3]:  # within one episode
                pos_now = truth[stamp][0][i]
                pos_then = truth[stamps[k]][0][i]
                track = pos_now + np.array(row[3:5])
                sq.append(np.sum((track - pos_then) ** 2))
        lag_rms[lag] = float(np.sqrt(np.mean(sq)))
    best_lag = min(lag_rms, key=lag_rms.get)
    figures = {
        "episodes": args.episodes, "pursuers": args.pursuers, "seed": args.seed, "robot_frames": len(rows),
        "camera_fps": config.camera.fps, "control_dt_s": dt,
        "position_error_std_m": float(np.std(err[:, 2:4])), "position_error_mean_m": err[:, 2:4].mean(0).tolist(),
        "heading_error_std_rad": float(np.std(err[:, 4])),
        "velocity_error_std_m_s": float(np.std(err[:, 5:7])),
        "dropout_rate": float(1.0 - measured.mean()),
        "latency_frames": best_lag, "latency_s": best_lag * frame_period,
        "latency_control_steps": int(round(best_lag * frame_period / dt)),
        "rms_by_lag_frames": lag_rms,
    }
    (out / "tracker_error.json").write_text(json.dumps(figures, indent=1) + "\n")
    for key, value in figures.items():
        if key != "rms_by_lag_frames":
            print(f"{key}: {value}")
    print("position RMS by lag (frames): " + ", ".join(f"{k}: {v:.4f}" for k, v in lag_rms.items()))


if __name__ == "__main__":
    main()

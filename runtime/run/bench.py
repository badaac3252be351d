"""End-to-end latency: frame capture → track → observation → policy → command → serial write.

Every node of a one-process session runs as in `run --mock` (real Zenoh bus, pty radio to
the simulated firmware) but every agent steps on every frame (control period = frame
period), so each frame yields one command per robot; a new episode every 100 frames keeps
the robots in the pool, and the camera watchdog is off (the bench waits for each frame's
commands, which a slow frame would turn into a camera-silent stop). Per frame: t_capture when the frame
is read, the tracker's Tracks publish, each agent's command publish, and the radio
bridge's serial write of the last robot's command. Reported: p50/p99 per stage and end to end.
"""

from __future__ import annotations

import platform
import threading
import time
from typing import Callable

import numpy as np

from ..config import mock_config
from .episodes import Run


def bench(n_pursuers: int = 6, frames: int = 300, warmup: int = 30, policy: str = "", fps: float = 20.0,
          on_session: Callable[[object], None] | None = None, paced: bool = False,
          on_frame: Callable[[int], None] | None = None) -> dict:
    """Latency percentiles (ms) over `frames` frames with n_pursuers pursuers and the evader, as fast as
    possible or `paced` at `fps` (a frame every 1/fps s of wall time, as a live camera gives them);
    `on_session(session)` runs before the first frame, `on_frame(k)` before frame k (benchmarks/bench_foxglove.py
    serves Foxglove there, and switches it on and off); "samples" holds (k, capture → serial write ms)."""
    config = mock_config(n_pursuers, policy={"pursuer": policy} if policy else {},
                         camera={"fps": fps}, safety={"max_command_rate_hz": 1000.0, "camera_timeout_s": 1e6})
    run = Run(config, None, print_fn=lambda s: None)
    if on_session is not None:
        try:
            on_session(run.session)
        except BaseException:
            run.close()
            raise
    run.dt = 1.0 / fps
    for node in run.session.agents:
        node.agent.ticks.dt = run.dt
    n_robots = len(run.team.ids)
    marks: dict[float, dict] = {}
    lock = threading.Lock()
    done = threading.Event()

    def written(cmd, t):
        with lock:
            m = marks.get(cmd.stamp)
            if m is not None:
                m["written"].append(t)
                if len(m["written"]) == n_robots:
                    done.set()

    def commanded(cmd, t):
        with lock:
            m = marks.get(cmd.stamp)
            if m is not None:
                m["commanded"].append(t)

    run.session.radio.bridge.on_written = written
    for node in run.session.agents:
        node.on_command = commanded
    pool, session = run.pool, run.session
    rows, samples = [], []
    start = time.monotonic()
    for k in range(frames + warmup):
        if on_frame is not None:
            on_frame(k)
        if paced:
            time.sleep(max(0.0, start + k / fps - time.monotonic()))  # pacing: the camera's frame rate
        if k % 100 == 0:
            pool.reset(k)
            session.start_episode(k // 100, k)
        frame = pool.read()
        done.clear()
        t_capture = time.perf_counter()
        with lock:
            marks[frame.timestamp] = {"commanded": [], "written": []}
        session.tracker.process(frame)
        t_tracks = time.perf_counter()
        ok = done.wait(0.5)
        with lock:
            m = marks.pop(frame.timestamp)
        if ok and k >= warmup:
            rows.append((t_tracks - t_capture, max(m["commanded"]) - t_capture, max(m["written"]) - t_capture))
            samples.append((k, 1000.0 * rows[-1][2]))
        pool.step()
    run.close()
    ms = np.array(rows) * 1000.0
    stages = ("track", "policy (last agent's command)", "serial write (last robot)")
    return {"robots": n_robots, "pursuers": n_pursuers, "frames": len(rows), "missed": frames - len(rows),
            "machine": f"{platform.machine()} {platform.processor() or ''} {_cpu()}".strip(),
            "python": platform.python_version(), "date": time.strftime("%Y-%m-%d"),
            "stages": {name: {"p50": float(np.percentile(ms[:, i], 50)), "p99": float(np.percentile(ms[:, i], 99))}
                       for i, name in enumerate(stages)}, "samples": samples}


def _cpu() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""


def report(result: dict) -> str:
    lines = [f"end-to-end latency, {result['pursuers']} pursuers + evader ({result['robots']} robots), "
             f"{result['frames']} frames ({result['missed']} incomplete); {result['machine']}, "
             f"Python {result['python']}, {result['date']}"]
    for name, s in result["stages"].items():
        lines.append(f"  capture → {name:32s} p50 {s['p50']:6.2f} ms   p99 {s['p99']:6.2f} ms")
    return "\n".join(lines)

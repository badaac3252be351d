"""`shark-runtime run --config pool.toml`: every node in one process on the real camera and radio.

One trial: the supervisor announces episode 0 (tracker and agents reset), the tracker tracks
every frame of the camera source in the calling thread (paced to the frames' timestamps
with `run.realtime`, for a recorded video), the agents step on the camera stamps and the
radio bridge writes their commands to the serial port. The trial ends on a tracked capture,
after `pool.horizon_s` of camera time, when the source ends, or on E-stop; closing stops
every robot. Nodes started elsewhere (`shark-runtime node …`) can join the hub's endpoints.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

from sharkswarm.vision import open_source

from .agents import load_checked_policy
from .config import ConfigError, RuntimeConfig
from .recording import SUMMARY_FILE, FrameRecorder, write_run_info
from .security import open_radio_link, rejections
from .session import Session
from .team import Team, nearest_pursuer

@dataclass
class TrialResult:
    ended: str  # why: "capture", "horizon", "camera source ended", "E-stop …"
    capturer: int | None
    capture_time_s: float | None
    closest_m: float | None  # smallest tracked pursuer–evader distance
    duration_s: float  # camera time
    frames: int

    def line(self) -> str:
        closest = "—" if self.closest_m is None else f"{self.closest_m:.2f} m"
        what = (f"captured by pursuer {self.capturer} at {self.capture_time_s:.2f} s" if self.capturer is not None
                else f"no capture ({self.ended}), closest {closest}")
        return f"trial: {what}; {self.frames} frames, {self.duration_s:.1f} s of camera time"


class LiveRun:
    """Camera source, serial link and every node of a session; `run()` runs one trial."""

    def __init__(self, config: RuntimeConfig, out: Path | None, print_fn: Callable[[str], None] = print):
        if config.is_mock:
            raise ConfigError("camera.source: a live run needs a camera (use --mock for the mock pool)")
        self.config, self.out, self.print = config, out, print_fn
        policy = load_checked_policy(config)
        self.team = Team.from_config(config, config.pool.dt or policy.card.dt)
        self.source = open_source(config.camera_spec(), fps=config.camera.fps)
        if out is not None:
            write_run_info(out, config, policy.path)
        self.frames: FrameRecorder | None = None  # opened at the first frame (its size)
        link = open_radio_link(config).start()
        self.session = Session(config, policy, self.team, link, out)
        self.stop_requested: str | None = None
        self.result: TrialResult | None = None

    def run(self) -> TrialResult:
        cfg, session = self.config, self.session
        session.supervisor.supervisor.start_episode(0, cfg.run.seed)
        session.wait_for_episode(0)
        closest, capture, ended, frames = None, None, None, 0
        t0 = wall0 = None
        stamp = 0.0
        while ended is None:
            if self.stop_requested:
                ended = self.stop_requested
                break
            frame = self.source.read()
            captured = time.perf_counter()
            if frame is None:
                ended = "camera source ended"
                break
            if t0 is None:
                t0, wall0 = frame.timestamp, time.monotonic()
            if cfg.run.realtime:
                time.sleep(max(0.0, wall0 + (frame.timestamp - t0) - time.monotonic()))
            tracks = session.tracker.process(frame, captured)
            if self.out is not None:
                if self.frames is None:
                    self.frames = FrameRecorder(self.out, getattr(self.source, "fps", cfg.camera.fps), frame.size)
                self.frames.write(frame, 0)
            frames += 1
            stamp = tracks.stamp
            gap = nearest_pursuer(tracks, self.team)
            if gap is not None:
                closest = gap[1] if closest is None else min(closest, gap[1])
                if gap[1] <= cfg.pool.capture_radius:
                    capture, ended = (gap[0], stamp - t0), "capture"
            if ended is None and stamp - t0 >= cfg.pool.horizon_s - 1e-9:
                ended = "horizon"
        if capture is None:
            session.supervisor.supervisor.end_episode(ended)
        self.result = TrialResult(ended, None if capture is None else capture[0],
                                  None if capture is None else capture[1], closest,
                                  0.0 if t0 is None else stamp - t0, frames)
        self.print(self.result.line())
        return self.result

    def summary(self) -> dict:
        r = self.result
        return {"trial": None if r is None else asdict(r),
                "team": {"pursuers": list(self.team.pursuer_ids), "evader": self.team.evader_id,
                         "evader_policy": self.config.policy.evader},
                "supervisor": self.session.supervisor.supervisor.summary(),
                "radio": dict(self.session.radio.bridge.counts), "radio_estopped": self.session.radio.bridge.estopped,
                "rejected": rejections(self.session)}

    def close(self) -> dict:
        """Stop every robot, close nodes, source and recordings; returns (and writes) the summary."""
        self.session.close()
        self.source.close()
        if self.frames is not None:
            self.frames.close()
        summary = self.summary()
        if self.out is not None:
            (self.out / SUMMARY_FILE).write_text(json.dumps(summary, indent=1))
        return summary

"""`shark-runtime run --config pool.toml`: every node in one process on the real camera and radio.

One trial: the supervisor announces episode 0 (tracker and agents reset), the tracker tracks
every frame of the camera source in the calling thread (paced to the frames' timestamps
with `run.realtime`, for a recorded video), the agents step on the camera stamps and the
radio bridge writes their commands to the serial port. The trial ends on a tracked capture,
after `pool.horizon_s` of camera time, when the source ends, or on E-stop; closing stops
every robot. Nodes started elsewhere (`shark-runtime node …`) can join the hub's endpoints.

It refuses to start when the radio port does not open within `radio.connect_timeout_s`
(`without_radio=True`, `run --without-radio`, runs anyway), and a trial during which the port
failed says so in its outcome and in summary.json.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

from sharkswarm.calibration import CalibrationError
from sharkswarm.calibration.pool import check_calibration
from sharkswarm.vision import open_source

from .agents import load_checked_policy
from .config import ConfigError, RuntimeConfig
from .recording import SUMMARY_FILE, FrameRecorder, write_run_info
from .security import open_radio_link, rejections
from .session import Session
from .team import Team, nearest_pursuer, tracked_capture
from .tracking import Pacer, load_calibration, marker_config


class RadioLinkError(ConfigError):
    """The radio port cannot be opened: the robots would not hear a single command."""


@dataclass
class TrialResult:
    ended: str  # why: "capture", "horizon", "camera source ended", "E-stop …"
    capturer: int | None
    capture_time_s: float | None
    closest_m: float | None  # smallest tracked pursuer–evader distance
    duration_s: float  # camera time
    frames: int
    link_lost: bool = False  # the radio port failed during the trial (frames unsent, reconnects)

    def line(self) -> str:
        closest = "—" if self.closest_m is None else f"{self.closest_m:.2f} m"
        if self.capturer is not None:
            what = f"captured by pursuer {self.capturer} at {self.capture_time_s:.2f} s"
        elif self.ended.startswith("E-stop"):
            what = f"{self.ended} at {self.duration_s:.2f} s, closest {closest}"
        else:
            what = f"no capture ({self.ended}), closest {closest}"
        link = "; RADIO LINK LOST during the trial" if self.link_lost else ""
        return f"trial: {what}; {self.frames} frames, {self.duration_s:.1f} s of camera time{link}"


def open_radio(config: RuntimeConfig, without_radio: bool = False) -> SerialLink:
    """The started serial link; RadioLinkError if its port does not open within radio.connect_timeout_s
    (unless `without_radio`)."""
    link = open_radio_link(config).start()
    deadline = time.monotonic() + config.radio.connect_timeout_s
    while not link.connected and time.monotonic() < deadline:
        time.sleep(0.01)
    if not link.connected and not without_radio:
        link.close()
        raise RadioLinkError(f"radio.port: cannot open {config.radio_url()} within "
                             f"{config.radio.connect_timeout_s:g} s; no robot would hear a command "
                             "(fix the port, or run with --without-radio to run anyway)")
    return link


def check_camera_calibration(config: RuntimeConfig) -> dict[int, float]:
    """ConfigError unless the camera's first frames see the reference markers where camera.calibration puts
    them (calibration/pool.py `check_calibration`: another camera's calibration, or a camera that moved);
    the per-marker RMS errors (px) otherwise. Reads the source through its own opening of it."""
    source = open_source(config.camera_spec(), fps=config.camera.fps)
    try:
        return check_calibration(source, load_calibration(config), marker_config(config),
                                 what=f"camera.source {config.camera.source!r}")
    except CalibrationError as err:
        raise ConfigError(f"camera.calibration: {err}") from None
    finally:
        source.close()


class LiveRun:
    """Camera source, serial link and every node of a session; `run()` runs one trial."""

    def __init__(self, config: RuntimeConfig, out: Path | None, print_fn: Callable[[str], None] = print,
                 without_radio: bool = False):
        if config.is_mock:
            raise ConfigError("camera.source: a live run needs a camera (use --mock for the mock pool)")
        self.config, self.out, self.print = config, out, print_fn
        policy = load_checked_policy(config)
        self.team = Team.from_config(config, config.pool.dt or policy.card.dt)
        self.stop_requested: str | None = None
        self.result: TrialResult | None = None
        self.frames: FrameRecorder | None = None  # opened at the first frame (its size)
        check_camera_calibration(config)
        self.source = open_source(config.camera_spec(), fps=config.camera.fps)
        try:
            link = open_radio(config, without_radio)
            if out is not None:
                write_run_info(out, config, policy.path)
            try:
                self.session = Session(config, policy, self.team, link, out)
            except BaseException:
                link.close()
                raise
        except BaseException:
            self.source.close()
            raise

    def run(self) -> TrialResult:
        cfg, session = self.config, self.session
        link = session.link
        unsent, reconnects = link.unsent, link.reconnects
        session.start_episode(0, cfg.run.seed, cancelled=lambda: self.stop_requested is not None)
        closest, capture, ended, frames = None, None, None, 0
        t0, pacer = None, Pacer()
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
                t0 = frame.timestamp
            if cfg.run.realtime:
                time.sleep(pacer.delay(frame.timestamp))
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
            if tracked_capture(tracks, self.team, cfg.pool.capture_radius) is not None:
                capture, ended = (gap[0], stamp - t0), "capture"
            if ended is None and stamp - t0 >= cfg.pool.horizon_s - 1e-9:
                ended = "horizon"
        if capture is None:
            session.supervisor.supervisor.end_episode(ended)
        link_lost = link.unsent > unsent or link.reconnects > reconnects or not link.connected
        self.result = TrialResult(ended, None if capture is None else capture[0],
                                  None if capture is None else capture[1], closest,
                                  0.0 if t0 is None else stamp - t0, frames, link_lost)
        self.print(self.result.line())
        return self.result

    def summary(self) -> dict:
        r = self.result
        return {"trial": None if r is None else asdict(r),
                "link_lost": None if r is None else r.link_lost,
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

"""The run loop: episodes on a pool — the simulated one (`--mock`) or the real one (`--config`) — and the run folder.

A pool (the `Pool` interface below) is a camera source and a radio port: the mock pool
(hil/pool.py `MockPool`: the simulated camera and the mock firmware's pty, over the simulated
world) or `LivePool` (runtime/run/live.py: a camera, stream or video and the serial device).
`Run` drives either the same way. Per camera frame the loop hands the frame to the tracker node,
which publishes its Tracks; everything else the loop learns from the bus, as every other
consumer does (`EpisodeWatch` on the hub's session): the tracks it scores (closest distance) and
the supervisor's CAPTURE, which ends the episode — the supervisor is the one capture authority.
On a simulated pool, at a control tick the loop waits until every live agent's command for that
tick has passed the radio bridge onto the pty (or `run.lockstep_timeout_s`), and after every frame
until the supervisor has handled it and its events have reached the loop, so results do not depend
on thread scheduling; then the simulated world advances one frame period (the firmware applies
what arrived over RF), and at an episode's end it waits until every node has handled its last
frame before the next START; a real pool moves by itself. With `run.realtime` the loop holds
each frame to the camera clock. An episode ends on the supervisor's CAPTURE, `pool.horizon_s` of
camera time, the end of the camera source, or E-stop; its result says which, and whether the
radio port failed during it. The simulated world's own capture is the mock's ground truth, kept
beside the result for scoring (`ground_truth_captured`), never an episode's end.
"""

from __future__ import annotations

import csv
import json
import logging
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Protocol

from sharkswarm.comms import schemas
from sharkswarm.comms.schemas import EventKind
from sharkswarm.comms.serial_link import SerialLink
from sharkswarm.vision import Frame

from ..config import RuntimeConfig
from ..nodes import progress
from ..nodes.agents import ControlTicks
from ..nodes.events import EpisodeStart
from ..nodes.radio import CONTROL_SOURCES
from ..nodes.team import Team, nearest_pursuer, team_arrays
from ..nodes.tracking import Pacer
from ..record.recording import SUMMARY_FILE, FrameRecorder, write_run_info
from .session import Session
from .wiring import policy_and_team

log = logging.getLogger(__name__)

RESULTS_CSV, RESULTS_JSON = "episodes.csv", "episodes.json"


class Pool(Protocol):
    """What a run drives: a camera source and a radio port, simulated or real."""

    simulated: bool  # a simulated world behind both: lockstep, seeded resets, a ground truth
    fps: float  # the camera's frame rate (the recording's)

    @property
    def time(self) -> float:
        """Camera time (s): the simulated clock, or the last frame's timestamp."""

    @property
    def ground_truth_captured(self) -> bool:
        """The simulated world's own capture, for scoring (False for the real pool, which has no ground truth)."""

    def open_link(self) -> SerialLink:
        """The started serial link on the pool's radio port (the mock firmware's pty or the serial device)."""

    def clock(self) -> float:
        """The radio bridge's clock (its rate limit): the simulated one, or the wall clock."""

    def read(self) -> Frame | None:
        """The next camera frame; None when the source has ended."""

    def reset(self, seed: int) -> None:
        """A new episode's initial state (the real pool: the operator placed the robots)."""

    def step(self) -> None:
        """The frame just read has been handled: the simulated world advances one frame period."""

    def close(self) -> None: ...


def open_pool(config: RuntimeConfig, team: Team, without_radio: bool = False) -> Pool:
    """The mock pool for the mock camera, else the configured camera and serial radio."""
    if config.is_mock:
        from sharkswarm.hil.pool import MockPool

        from ..nodes.tracking import marker_config, mock_rig

        if list(team.ids) != list(range(len(team.ids))):
            raise ValueError(f"the mock pool needs robot ids 0…{len(team.ids) - 1} in world order "
                             f"(pursuers first, the evader last), got {list(team.ids)}")
        cam = config.camera
        return MockPool(team.world, mock_rig(config), marker_config(config), cam.fps, seed=config.run.seed,
                        noise_std=cam.noise_std, blur_sigma_px=cam.blur_sigma_px,
                        failsafe_timeout=config.radio.failsafe_timeout, repeat_period=config.radio.repeat_period)
    from .live import LivePool

    return LivePool(config, without_radio)


@dataclass
class EpisodeResult:
    episode: int
    seed: int
    captured: bool  # the supervisor's CAPTURE (from the tracked poses)
    capture_time_s: float | None
    capturer: int | None
    ground_truth_captured: bool  # the simulated world's own capture (the mock pool's ground truth)
    ground_truth_capture_time_s: float | None  # from the episode start, to the end of its frame period
    closest_m: float | None  # smallest tracked pursuer–evader distance (None: never both tracked)
    duration_s: float  # camera time
    frames: int
    lockstep_timeouts: int
    ended: str = ""  # "capture", "horizon", "camera source ended" or "E-stop (…)"
    link_lost: bool = False  # the radio port failed during the episode (frames unsent or reconnected)

    def line(self) -> str:
        """The outcome of an episode in the simulated pool."""
        truth = (f"ground truth: {self.ground_truth_capture_time_s:.2f} s" if self.ground_truth_captured
                 else "ground truth: no capture")
        what = self._decided()
        if what is None:
            closest = self._closest(3 if self.ground_truth_captured else 2)
            what = f"escaped until the horizon ({self.duration_s:.1f} s), closest {closest}"
        return f"episode {self.episode} (seed {self.seed}): {what}; {truth}{self._link('episode')}"

    def trial_line(self) -> str:
        """The outcome of a trial in the real pool."""
        what = self._decided() or f"no capture ({self.ended}), closest {self._closest(2)}"
        return (f"trial: {what}; {self.frames} frames, {self.duration_s:.1f} s of camera time"
                f"{self._link('trial')}")

    def _decided(self) -> str | None:
        if self.captured:
            return f"captured by pursuer {self.capturer} at {self.capture_time_s:.2f} s"
        if self.ended.startswith("E-stop"):
            return f"{self.ended} at {self.duration_s:.2f} s, closest {self._closest(2)}"
        return None

    def _closest(self, digits: int) -> str:
        return "—" if self.closest_m is None else f"{self.closest_m:.{digits}f} m"

    def _link(self, what: str) -> str:
        return f"; RADIO LINK LOST during the {what}" if self.link_lost else ""


class EpisodeWatch:
    """What the run loop learns from the bus (it subscribes on the hub's session): the tracks, scored as
    the closest pursuer–evader distance, and the supervisor's CAPTURE of the current episode."""

    def __init__(self, bus, team: Team):
        self.team = team
        self.start: EpisodeStart | None = None
        self.capture: tuple[int, float] | None = None  # (capturer, camera stamp) of the supervisor's CAPTURE
        self.closest: float | None = None
        self.tracks_stamp: float | None = None  # of the latest Tracks received
        self.supervisor_events = 0  # events received from the supervisor (the lockstep compares its count)
        self._lock = threading.Lock()
        bus.on_tracks(self._tracks)
        bus.on_events(self._event)

    def reset(self) -> None:
        with self._lock:
            self.capture, self.closest = None, None

    def _tracks(self, tracks: schemas.Tracks) -> None:
        gap = nearest_pursuer(tracks, self.team)
        with self._lock:
            if gap is not None:
                self.closest = gap[1] if self.closest is None else min(self.closest, gap[1])
            self.tracks_stamp = tracks.stamp
        progress.notify()

    def _event(self, event: schemas.Event) -> None:
        if event.source not in CONTROL_SOURCES:
            return
        with self._lock:
            self.supervisor_events += 1
            if event.kind == EventKind.CAPTURE and self.capture is None:
                self.capture = (event.robot_id, event.stamp)
        progress.notify()


class Run:
    """A run on a pool: builds it and every node, runs episodes, writes the run folder.

    `without_radio`: a real pool whose radio port does not open runs anyway (its episodes are
    marked link lost); by default it refuses to start (live.RadioLinkError)."""

    def __init__(self, config: RuntimeConfig, out: Path | None, print_fn: Callable[[str], None] = log.info,
                 without_radio: bool = False):
        self.config, self.out, self.print = config, out, print_fn
        policy, self.team = policy_and_team(config)
        self.dt = self.team.world.dt
        self.results: list[EpisodeResult] = []
        self.stop_requested: str | None = None  # set to a reason to end the run after this frame
        self.frame_hooks: list[Callable[[object], None]] = []  # called with the run each frame (fault tests)
        self.camera_frozen = False  # fault tests: no frame is read while set
        self.frames: FrameRecorder | None = None  # opened at the first frame (its size)
        self.pool = open_pool(config, self.team, without_radio)
        try:
            link = self.pool.open_link()
            try:
                if out is not None:
                    write_run_info(out, config, policy.path)
                self.session = Session(config, policy, self.team, link, out, clock=self.pool.clock)
            except BaseException:
                link.close()
                raise
            try:
                self.watch = EpisodeWatch(self.session.hub, self.team)
            except BaseException:
                self.session.close()  # closes the link too
                raise
        except BaseException:
            self.pool.close()
            raise

    # ---- episodes ---------------------------------------------------------------------
    def run(self, episodes: int) -> list[EpisodeResult]:
        for k in range(episodes):
            if self.stop_requested:
                break
            result = self.episode(k, self.config.run.seed + k)
            self.results.append(result)
            self.print(result.line() if self.pool.simulated else result.trial_line())
            self._write_results()
        return self.results

    def episode(self, k: int, seed: int) -> EpisodeResult:
        cfg, pool, session, watch = self.config, self.pool, self.session, self.watch
        pool.reset(seed)
        link = session.link
        unsent, reconnects = link.unsent, link.reconnects
        watch.reset()
        session.start_episode(k, seed, cancelled=lambda: self.stop_requested is not None)
        ticks, pacer = ControlTicks(self.dt), Pacer()
        t0 = truth_time = last = None
        timeouts = frames = 0
        while True:
            if self.stop_requested:
                ended = self.stop_requested
                break
            for hook in self.frame_hooks:
                hook(self)
            frame = None if self.camera_frozen else pool.read()
            if frame is None and not self.camera_frozen:
                ended = "camera source ended"
                break
            if t0 is None:
                t0 = pool.time
            frames += 1
            if cfg.run.realtime:
                time.sleep(pacer.delay(pool.time))  # pacing: the mock camera's frame period
            if frame is not None:
                tracks = session.tracker.process(frame, time.perf_counter())
                last = tracks.stamp
                if self.out is not None:
                    if self.frames is None:
                        self.frames = FrameRecorder(self.out, pool.fps, frame.size)
                    self.frames.write(frame, k)
                if pool.simulated and ticks.due(tracks.stamp) and team_arrays(tracks, self.team) is not None:
                    ticks.advance(tracks.stamp)
                    timeouts += not self._wait_for_commands(tracks.stamp)
                if pool.simulated:
                    timeouts += not self._wait_for_supervisor(tracks.stamp)
            if watch.capture is not None:
                ended = "capture"
                break
            if pool.time - t0 >= cfg.pool.horizon_s - 1e-9:
                ended = "horizon"
                break
            pool.step()
            if truth_time is None and pool.ground_truth_captured:
                truth_time = pool.time - t0  # the end of the frame period it happened in
        if pool.simulated and last is not None:
            timeouts += not self._wait_for_nodes(last)
        session.supervisor.supervisor.finish_episode(ended)
        link_lost = link.unsent > unsent or link.reconnects > reconnects or not link.connected
        capturer, capture_time = (None, None) if watch.capture is None else (watch.capture[0], watch.capture[1] - t0)
        return EpisodeResult(k, seed, watch.capture is not None, capture_time, capturer, pool.ground_truth_captured,
                             truth_time, watch.closest, 0.0 if t0 is None else pool.time - t0, frames, timeouts,
                             ended, link_lost)

    def _wait_for_commands(self, stamp: float) -> bool:
        """Wait until every live agent's command stamped `stamp` has been handled by the radio bridge."""
        bridge = self.session.radio.bridge
        live = [a.agent.robot_id for a in self.session.agents if not a.closed]
        return progress.wait_for(lambda: all(bridge.last_stamp.get(i) == stamp for i in live),
                                 self.config.run.lockstep_timeout_s)

    def _wait_for_supervisor(self, stamp: float) -> bool:
        """Wait until the supervisor has handled the Tracks stamped `stamp` and every event it has published
        (a CAPTURE) and those Tracks have reached the loop over the bus."""
        supervisor, watch = self.session.supervisor.supervisor, self.watch
        return progress.wait_for(lambda: supervisor.handled == stamp and watch.tracks_stamp == stamp
                                 and watch.supervisor_events == len(supervisor.log), self.config.run.lockstep_timeout_s)

    def _wait_for_nodes(self, stamp: float) -> bool:
        """Wait until the supervisor and every live agent have handled the Tracks stamped `stamp`, the
        episode's last: one still handling it after the next START would take it for that episode's."""
        supervisor, agents = self.session.supervisor.supervisor, self.session.agents
        return progress.wait_for(lambda: supervisor.handled == stamp and all(a.tracks_stamp == stamp
                                                                           for a in agents if not a.closed),
                                 self.config.run.lockstep_timeout_s)

    # ---- results ----------------------------------------------------------------------
    def summary(self) -> dict:
        n = len(self.results)
        captured = sum(r.captured for r in self.results)
        out = {"episodes": n, "captured": captured, "success_rate": captured / n if n else 0.0}
        if self.pool.simulated:
            out["ground_truth_captures"] = sum(r.ground_truth_captured for r in self.results)
        else:  # one trial per start
            trial = self.results[0] if self.results else None
            out.update(trial=None if trial is None else asdict(trial),
                       link_lost=None if trial is None else trial.link_lost)
        bridge = self.session.radio.bridge
        return {**out, "team": {"pursuers": list(self.team.pursuer_ids), "evader": self.team.evader_id,
                                "evader_policy": self.config.policy.evader},
                "dt": self.dt, "stopped_early": self.stop_requested,
                "link_lost_episodes": [r.episode for r in self.results if r.link_lost],
                "supervisor": self.session.supervisor.supervisor.summary(),
                "radio": dict(bridge.counts), "radio_estopped": bridge.estopped, "rejected": self.session.rejections()}

    def _write_results(self) -> None:
        if self.out is None:
            return
        rows = [asdict(r) for r in self.results]
        (self.out / RESULTS_JSON).write_text(json.dumps(rows, indent=1))
        with open(self.out / RESULTS_CSV, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)

    def close(self) -> dict:
        """Stop every robot, close nodes, pool and recordings; returns (and writes) the summary."""
        self.session.close()
        if self.frames is not None:
            self.frames.close()
        self.pool.close()
        summary = self.summary()
        if self.out is not None:
            (self.out / SUMMARY_FILE).write_text(json.dumps(summary, indent=1))
        return summary

    def __enter__(self) -> "Run":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

"""Mock hardware-in-the-loop episodes: the lockstep loop, outcomes and the run folder.

Per camera frame: the mock camera renders the world, the tracker node publishes its
Tracks; at a control tick the loop waits until every live agent's command for that tick
has passed the radio bridge onto the pty (or `run.lockstep_timeout_s`), so results do not
depend on thread scheduling; then the simulated pool advances one frame period (the
firmware applies what arrived over RF). An episode ends on capture — tracked (any pursuer
within R_c of the evader in the tracks) or in the simulator — at the horizon, or on E-stop;
its result says which, and whether the radio link failed during it.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

from sharkswarm.comms.serial_link import SerialLink

from .agents import ControlTicks, load_checked_policy
from .config import RuntimeConfig
from .mock import MockPool
from .recording import SUMMARY_FILE, FrameRecorder, write_run_info
from .security import rejections
from .session import Session
from .team import Team, nearest_pursuer, team_arrays, tracked_capture

RESULTS_CSV, RESULTS_JSON = "episodes.csv", "episodes.json"


@dataclass
class EpisodeResult:
    episode: int
    seed: int
    captured: bool  # from the tracked poses
    capture_time_s: float | None
    capturer: int | None
    captured_in_simulator: bool
    simulator_capture_time_s: float | None  # from the episode start, to the end of its frame period
    closest_m: float  # smallest tracked pursuer–evader distance
    duration_s: float
    frames: int
    lockstep_timeouts: int
    ended: str = ""  # "capture", "captured in the simulator", "horizon" or "E-stop (…)"
    link_lost: bool = False  # the radio port failed during the episode (frames unsent or reconnected)

    def line(self) -> str:
        sim = (f"simulator: {self.simulator_capture_time_s:.2f} s" if self.captured_in_simulator
               else "simulator: no capture")
        if self.captured:
            what = f"captured by pursuer {self.capturer} at {self.capture_time_s:.2f} s"
        elif self.ended.startswith("E-stop"):
            what = f"{self.ended} at {self.duration_s:.2f} s, closest {self.closest_m:.2f} m"
        elif self.captured_in_simulator:
            what = f"captured in the simulator only (tracked closest {self.closest_m:.3f} m)"
        else:
            what = f"escaped until the horizon ({self.duration_s:.1f} s), closest {self.closest_m:.2f} m"
        link = "; RADIO LINK LOST during the episode" if self.link_lost else ""
        return f"episode {self.episode} (seed {self.seed}): {what}; {sim}{link}"


class MockRun:
    """A --mock run: builds the mock pool and every node, runs episodes, writes the run folder."""

    def __init__(self, config: RuntimeConfig, out: Path | None, print_fn: Callable[[str], None] = print,
                 faults=None):
        self.config, self.out, self.print = config, out, print_fn
        policy = load_checked_policy(config)
        self.dt = config.pool.dt or policy.card.dt
        self.team = Team.from_config(config, self.dt)
        self.results: list[EpisodeResult] = []
        self.stop_requested: str | None = None  # set to a reason to end the run after this frame
        self.frame_hooks: list[Callable[[object], None]] = []  # called with each episode loop (fault tests)
        self.camera_frozen = False
        self.pool = MockPool(config, self.team, **({"faults": faults} if faults is not None else {}))
        self.frames = self.session = None
        try:
            if out is not None:
                write_run_info(out, config, policy.path)
                self.frames = FrameRecorder(out, config.camera.fps, self.pool.camera.image_size)
            link = SerialLink(self.pool.radio.port, self.pool.pool.keys, repeat_period=config.radio.repeat_period).start()
            self.session = Session(config, policy, self.team, link, out, clock=lambda: self.pool.time)
        except BaseException:
            self._close_devices()
            raise

    # ---- episodes ---------------------------------------------------------------------
    def run(self, episodes: int) -> list[EpisodeResult]:
        for k in range(episodes):
            if self.stop_requested:
                break
            result = self.episode(k, self.config.run.seed + k)
            self.results.append(result)
            self.print(result.line())
            self._write_results()
        return self.results

    def episode(self, k: int, seed: int) -> EpisodeResult:
        cfg, pool, session = self.config, self.pool, self.session
        pool.reset(seed)
        link = session.link
        unsent, reconnects = link.unsent, link.reconnects
        session.start_episode(k, seed, cancelled=lambda: self.stop_requested is not None)
        ticks = ControlTicks(self.dt)
        t0, wall0 = pool.time, time.monotonic()
        closest, capture, timeouts, sim_time = math.inf, None, 0, None
        world = pool.world
        while not self.stop_requested:
            for hook in self.frame_hooks:
                hook(self)
            if not self.camera_frozen:
                frame = pool.read()
                tracks = session.tracker.process(frame, time.perf_counter())
                if self.frames is not None:
                    self.frames.write(frame, k)
                if ticks.due(tracks.stamp) and team_arrays(tracks, self.team) is not None:
                    ticks.advance(tracks.stamp)
                    timeouts += not self._wait_for_commands(tracks.stamp)
                gap = nearest_pursuer(tracks, self.team)
                if gap is not None:
                    closest = min(closest, gap[1])
                if tracked_capture(tracks, self.team, cfg.pool.capture_radius) is not None:
                    capture = (gap[0], tracks.stamp - t0)
            if capture is not None or bool(world.captured[0]) or pool.time - t0 >= cfg.pool.horizon_s - 1e-9:
                break
            if cfg.run.realtime:
                time.sleep(max(0.0, wall0 + (pool.time - t0) - time.monotonic()))
            pool.step()
            if sim_time is None and world.captured[0]:
                sim_time = pool.time - t0  # the end of the frame period it happened in
        ended = ("capture" if capture is not None else self.stop_requested if self.stop_requested
                 else "captured in the simulator" if world.captured[0] else "horizon")
        if capture is None:
            session.supervisor.supervisor.end_episode(ended)
        link_lost = link.unsent > unsent or link.reconnects > reconnects or not link.connected
        return EpisodeResult(k, seed, capture is not None, None if capture is None else capture[1],
                             None if capture is None else capture[0], bool(world.captured[0]),
                             sim_time, closest, pool.time - t0,
                             round((pool.time - t0) / pool.frame_period) + 1, timeouts, ended, link_lost)

    def _wait_for_commands(self, stamp: float) -> bool:
        """Wait until every live agent's command stamped `stamp` has been handled by the radio bridge."""
        bridge = self.session.radio.bridge
        live = [a.agent.robot_id for a in self.session.agents if not a.closed]
        deadline = time.monotonic() + self.config.run.lockstep_timeout_s
        while any(bridge.last_stamp.get(i) != stamp for i in live):
            if time.monotonic() > deadline:
                return False
            time.sleep(0.0002)
        return True

    # ---- results ----------------------------------------------------------------------
    def summary(self) -> dict:
        n = len(self.results)
        captured = sum(r.captured for r in self.results)
        return {"episodes": n, "captured": captured, "success_rate": captured / n if n else 0.0,
                "captured_in_simulator": sum(r.captured_in_simulator for r in self.results),
                "team": {"pursuers": list(self.team.pursuer_ids), "evader": self.team.evader_id,
                         "evader_policy": self.config.policy.evader},
                "dt": self.dt, "stopped_early": self.stop_requested,
                "link_lost_episodes": [r.episode for r in self.results if r.link_lost],
                "supervisor": self.session.supervisor.supervisor.summary(),
                "radio": dict(self.session.radio.bridge.counts), "radio_estopped": self.session.radio.bridge.estopped,
                "rejected": rejections(self.session)}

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
        """Stop every robot, close nodes and recordings; returns (and writes) the summary."""
        self.session.close()
        self._close_devices()
        summary = self.summary()
        if self.out is not None:
            (self.out / SUMMARY_FILE).write_text(json.dumps(summary, indent=1))
        return summary

    def _close_devices(self) -> None:
        if self.frames is not None:
            self.frames.close()
        self.pool.close()

    def __enter__(self) -> "MockRun":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

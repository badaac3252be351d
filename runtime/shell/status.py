"""The live status display of a run and the E-stop key.

`StatusBoard` collects, from the tracker node's and the radio bridge's hooks, the frame
rate, each robot's track state, the last command written to it, its link (age of its last
telemetry, firmware state) and the latency frame capture → serial write. `render_table`
and `render_line` turn a `StatusSnapshot` into text; `StatusDisplay` redraws the table in
place a few times a second on a terminal, or logs one line every few seconds otherwise.
`EstopKeys` reads single keys from an interactive stdin (cbreak mode, restored on exit):
space or `e` → E-stop.
"""

from __future__ import annotations

import collections
import os
import select
import sys
import termios
import threading
import time
import tty
from dataclasses import dataclass, field
from typing import Callable, TextIO

import numpy as np

from sharkswarm.comms import schemas

ESTOP_KEYS = (" ", "e", "E")
LATENCY_WINDOW = 200  # commands per robot in the latency percentiles


@dataclass(frozen=True)
class RobotStatus:
    robot_id: int
    role: str  # "pursuer" | "evader"
    track: str  # "tracking" (seen this frame) | "coasting" | "lost"
    x: float | None
    y: float | None
    command: tuple[float, float] | None  # (ω Hz, b rad) last written
    stopped: str | None  # why the radio bridge holds it, None = running
    link_age_s: float | None  # since its last telemetry; None = never heard
    link_stale: bool  # no reply for radio.telemetry_stale_s (the radio bridge's verdict)
    firmware: str | None  # failsafe state of its last telemetry
    latency_ms: tuple[float, float] | None  # (p50, p99) capture → serial write


@dataclass(frozen=True)
class StatusSnapshot:
    episode: int | None  # the supervisor's current episode (None before the first)
    camera_s: float  # latest camera stamp
    fps: float  # tracked frames per second of wall time
    robots: tuple[RobotStatus, ...]
    estopped: bool  # latched by the supervisor or at the radio bridge
    interventions: dict[str, int]
    rejected: dict[str, int] = field(default_factory=dict)  # RF frames and bus payloads by reason, ignored control events


def _num(value: float | None, fmt: str) -> str:
    return "—" if value is None else format(value, fmt)


def render_table(s: StatusSnapshot) -> str:
    """A compact multi-line table for a terminal."""
    head = (f"episode {_num(s.episode, 'd')}   camera {s.camera_s:8.2f} s   {s.fps:5.1f} fps   "
            + ("E-STOP (latched)" if s.estopped else "E-stop: space or e"))
    rows = [head, f"{'robot':>5} {'role':7} {'track':8} {'x m':>6} {'y m':>6} {'ω Hz':>5} {'b rad':>6} "
                  f"{'link':>7} {'firmware':8} {'p50/p99 ms':>11}  stopped"]
    for r in s.robots:
        omega, offset = r.command if r.command is not None else (None, None)
        link = "—" if r.link_age_s is None else f"{1000 * r.link_age_s:5.0f}ms"
        link = f"STALE {link.strip()}" if r.link_stale else link
        latency = "—" if r.latency_ms is None else f"{r.latency_ms[0]:.1f}/{r.latency_ms[1]:.1f}"
        rows.append(f"{r.robot_id:>5} {r.role:7} {r.track:8} {_num(r.x, '6.2f'):>6} {_num(r.y, '6.2f'):>6} "
                    f"{_num(omega, '5.2f'):>5} {_num(offset, '6.2f'):>6} {link:>7} {r.firmware or '—':8} "
                    f"{latency:>11}  {r.stopped or ''}")
    if s.interventions:
        rows.append("interventions: " + ", ".join(f"{k} {v}" for k, v in sorted(s.interventions.items())))
    if s.rejected:
        rows.append("rejected: " + ", ".join(f"{k} {v}" for k, v in sorted(s.rejected.items())))
    return "\n".join(rows)


def render_line(s: StatusSnapshot) -> str:
    """One log line: time, fps, and per robot its track state, command and latency p99."""
    parts = ([f"episode {_num(s.episode, 'd')}", f"t {s.camera_s:.1f} s", f"{s.fps:.1f} fps"]
             + (["E-STOP"] if s.estopped else []))
    for r in s.robots:
        cmd = "—" if r.command is None else f"{r.command[0]:.2f}/{r.command[1]:+.2f}"
        p99 = "" if r.latency_ms is None else f" {r.latency_ms[1]:.1f}ms"
        parts.append(f"{r.robot_id}:{r.track}{' STOP' if r.stopped else ''} {cmd}{p99}")
    return " | ".join(parts)


class StatusBoard:
    """What the display shows, fed by hooks: `tracked(tracks, t_capture)`, `written(cmd, t)`."""

    def __init__(self, roles: dict[int, str], clock: Callable[[], float] = time.perf_counter):
        self.roles, self.clock = roles, clock
        self.tracks: schemas.Tracks | None = None
        self._captured: collections.OrderedDict[float, float] = collections.OrderedDict()  # stamp → capture time
        self._frames: collections.deque[float] = collections.deque(maxlen=40)  # wall times of tracked frames
        self._latency = {i: collections.deque(maxlen=LATENCY_WINDOW) for i in roles}
        self._lock = threading.Lock()

    def tracked(self, tracks: schemas.Tracks, t_capture: float) -> None:
        with self._lock:
            self.tracks = tracks
            self._frames.append(self.clock())
            self._captured[tracks.stamp] = t_capture
            while len(self._captured) > 32:
                self._captured.popitem(last=False)

    def written(self, cmd: schemas.Command, t: float) -> None:
        with self._lock:
            t_capture = self._captured.get(cmd.stamp)
            if t_capture is not None and cmd.robot_id in self._latency:
                self._latency[cmd.robot_id].append(1000.0 * (t - t_capture))

    def fps(self) -> float:
        with self._lock:
            frames = list(self._frames)
        if len(frames) < 2 or frames[-1] == frames[0]:
            return 0.0
        return (len(frames) - 1) / (frames[-1] - frames[0])

    def snapshot(self, bridge, supervisor, bus_rejected: Callable[[], dict] | None = None) -> StatusSnapshot:
        """The current status from the board, the radio bridge and the supervisor; `bus_rejected()`: bus
        payloads the nodes dropped, by reason (run/session.py `Session.rejections`)."""
        with self._lock:
            tracks = self.tracks
            latency = {i: (float(np.percentile(d, 50)), float(np.percentile(d, 99))) if d else None
                       for i, d in self._latency.items()}
        poses = {p.robot_id: p for p in tracks.robots} if tracks is not None else {}
        now = bridge.link.monotonic()  # the clock the serial link stamps telemetry with
        robots = []
        for i, role in self.roles.items():
            p = poses.get(i)
            heard = bridge.link.telemetry.get(bridge.address[i])
            robots.append(RobotStatus(
                i, role, "lost" if p is None else "tracking" if p.measured else "coasting",
                None if p is None else p.x, None if p is None else p.y, bridge.last_command.get(i),
                "E-stop" if bridge.estopped else bridge.stopped.get(i),
                None if heard is None else now - heard.received, i in bridge.stale,
                None if heard is None else heard.telemetry.failsafe.name,
                latency[i]))
        episode = None if supervisor.start is None else supervisor.start.episode
        rejected = {f"rf {k}": v for k, v in bridge.link.rejected.items()}
        rejected.update((k, v) for k, v in bridge.counts.items() if k.startswith("ignored"))
        if bus_rejected is not None:
            rejected.update((f"bus {k}", v) for k, v in bus_rejected().items())
        return StatusSnapshot(episode, 0.0 if tracks is None else tracks.stamp, self.fps(), tuple(robots),
                              supervisor.estopped or bridge.estopped, dict(supervisor.interventions), rejected)


class StatusDisplay:
    """Redraws the status table in place every `period` s on a terminal; else one line every `log_period` s.

    `print(text)` writes a line above the table (episode outcomes), so the two do not mix.
    """

    def __init__(self, snapshot: Callable[[], StatusSnapshot], out: TextIO | None = None,
                 period: float = 0.3, log_period: float = 5.0):
        self.snapshot, self.out = snapshot, out or sys.stdout
        self.interactive = self.out.isatty()
        self.period = period if self.interactive else log_period
        self._drawn = 0  # lines of the table on screen
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="status-display", daemon=True)

    def start(self) -> "StatusDisplay":
        self._thread.start()
        return self

    def print(self, text: str) -> None:
        with self._lock:
            self._erase()
            self.out.write(text + "\n")
            self.out.flush()

    def refresh(self) -> None:
        snap = self.snapshot()
        with self._lock:
            if self.interactive:
                self._erase()
                table = render_table(snap)
                self.out.write(table + "\n")
                self._drawn = table.count("\n") + 1
            else:
                self.out.write(render_line(snap) + "\n")
            self.out.flush()

    def _erase(self) -> None:
        if self._drawn:
            self.out.write(f"\x1b[{self._drawn}F\x1b[J")  # up to the table's first line, clear below
            self._drawn = 0

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self.refresh()

    def stop(self) -> None:
        """Stop redrawing; the last table stays on screen."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)


class EstopKeys:
    """Single keys from an interactive stdin: space or `e` calls `estop`. A context manager.

    The terminal is put in cbreak mode (keys arrive unbuffered, Ctrl-C still signals) and
    restored on exit; with a stdin that is not a terminal it does nothing.
    """

    def __init__(self, estop: Callable[[str], None], stdin: TextIO | None = None):
        self.estop, self.stdin = estop, stdin or sys.stdin
        self.active = False
        self._saved = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def handle_key(self, key: str) -> bool:
        """Act on one key; True if it was the E-stop."""
        if key in ESTOP_KEYS:
            self.estop(f"key {key!r}")
            return True
        return False

    def __enter__(self) -> "EstopKeys":
        try:
            interactive = self.stdin.isatty()
        except (AttributeError, ValueError):
            interactive = False
        if interactive:
            fd = self.stdin.fileno()
            self._saved = termios.tcgetattr(fd)
            tty.setcbreak(fd)
            self.active = True
            self._thread = threading.Thread(target=self._read, args=(fd,), name="estop-keys", daemon=True)
            self._thread.start()
        return self

    def _read(self, fd: int) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.1)
            if ready:
                data = os.read(fd, 1).decode("latin-1")
                if not data:
                    return
                self.handle_key(data)

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._saved is not None:
            termios.tcsetattr(self.stdin.fileno(), termios.TCSADRAIN, self._saved)
            self._saved = None
        self.active = False


"""The radio bridge: bus commands → RF frames over the serial link, telemetry → bus.

It is the last hop before the robots, so it enforces what the supervisor decides (control
events from any other node are ignored and counted; the secured bus lets only the supervisor
publish under its name): a
robot stopped by a STOP/CAPTURE event (or everyone, robot −1; E-stop latches) gets RF
STOP and no further commands until a START event. It also applies the command limits:
ω and b are clamped to the robot's range, and a command that comes sooner than
1 / max_command_rate_hz after the robot's last *forwarded* one, on the bridge's own clock
(never the sender's stamp; restarted by each episode START), is dropped; the first
intervention of each kind per robot is a SAFETY event. A command the bus refused before it
got here (`refused`: its payload names another robot than its key robots/<id>/command, the
only key the ACL lets that robot's agent publish; or malformed) is counted, and a SAFETY event
once per key.

Robots that get no command (stopped, or before their first) are asked for telemetry with a
heartbeat each telemetry period. Telemetry is published once per reply received (never a stale sample again); a robot that
has not replied for `radio.telemetry_stale_s` gets a SAFETY event "telemetry stale" (and
one when replies resume), and `stale` lists it for the status display. A command written
while the port is down counts as "unsent (port down)", not as forwarded.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from typing import Callable

from sharkswarm.comms import schemas
from sharkswarm.comms.schemas import EventKind
from sharkswarm.comms.serial_link import SerialLink

from . import progress
from .events import ALL, EpisodeStart
from .team import Team

CONTROL_EVENTS = (EventKind.START, EventKind.STOP, EventKind.CAPTURE, EventKind.ESTOP)
CONTROL_SOURCES = ("supervisor", "")  # the supervisor's key on the bus; "" handed over in-process


class RadioBridge:
    """Commands to robots through `link`; `publish` sends events and telemetry to the bus."""

    def __init__(self, link: SerialLink, team: Team, safety, publish: Callable[[schemas.Message], None],
                 clock: Callable[[], float] = time.monotonic, telemetry_stale_s: float = 0.5):
        """`safety`: the pool config's [safety] section (config.SafetySection); `telemetry_stale_s`: radio's."""
        self.link, self.team, self.publish, self.clock = link, team, publish, clock
        self.address = dict(zip(team.ids, team.addresses))
        self.robot_of_address = {a: r for r, a in self.address.items()}
        s = safety
        self.max_omega = {i: s.max_omega_hz if s.max_omega_hz is not None else team.profile(i).max_frequency
                          for i in team.ids}
        self.max_offset = {i: s.max_offset_rad if s.max_offset_rad is not None else team.profile(i).max_offset
                           for i in team.ids}
        self.min_interval = 1.0 / s.max_command_rate_hz
        self.telemetry_stale_s = telemetry_stale_s
        self.started_at = link.monotonic()  # telemetry ages run on the link's clock, which stamps the replies
        self.stale: set[int] = set()  # robots whose telemetry is stale
        self._published: dict[int, float] = {}  # robot → receive time of its last published telemetry
        self.last_forwarded: dict[int, float] = {}  # robot → bridge clock of its last forwarded command
        self.start: EpisodeStart | None = None  # the current episode
        self.stopped: dict[int, str] = {}  # robot id → why
        self.estopped = False
        self.last_stamp: dict[int, float] = {}  # robot → camera stamp of the last command handled
        self.last_command: dict[int, tuple[float, float]] = {}  # robot → (ω, b) written
        self.counts: Counter[str] = Counter()
        self.on_written: Callable[[schemas.Command, float], None] | None = None  # latency probe
        self._warned: set[tuple[str, int]] = set()
        self._lock = threading.RLock()

    # ---- commands -------------------------------------------------------------------
    def on_command(self, cmd: schemas.Command) -> None:
        with self._lock:
            if cmd.robot_id not in self.address:
                self.counts["unknown robot"] += 1
                return
            try:
                written = self._forward(cmd)
            finally:  # once the frame is on the port: the mock run's lockstep waits for this stamp
                self.last_stamp[cmd.robot_id] = cmd.stamp
                progress.notify()
        if written and self.on_written is not None:
            self.on_written(cmd, time.perf_counter())

    def _forward(self, cmd: schemas.Command) -> bool:
        """Hold, drop, clamp and write one command (under the lock); whether it was written."""
        if self.estopped or cmd.robot_id in self.stopped:
            self.counts["held (stopped)"] += 1
            return False
        now = self.clock()
        previous = self.last_forwarded.get(cmd.robot_id)
        if previous is not None and now - previous < self.min_interval - 1e-9:
            self.counts["dropped (rate limit)"] += 1
            self._safety("rate", cmd.robot_id, f"commands faster than {1 / self.min_interval:g} Hz dropped")
            return False
        omega = min(max(cmd.omega, 0.0), self.max_omega[cmd.robot_id])
        offset = min(max(cmd.offset, -self.max_offset[cmd.robot_id]), self.max_offset[cmd.robot_id])
        if (omega, offset) != (cmd.omega, cmd.offset):
            self.counts["clamped (range)"] += 1
            self._safety("range", cmd.robot_id, f"command ({cmd.omega:.3f} Hz, {cmd.offset:.3f} rad) clamped")
        try:
            self.link.set_command(self.address[cmd.robot_id], omega, offset)
        except ValueError as err:  # beyond what a SET_CPG frame carries (a profile over the wire range)
            self.counts["rejected (wire range)"] += 1
            self._safety("wire", cmd.robot_id, f"command not sent: {err}")
            return False
        self.last_command[cmd.robot_id] = (omega, offset)
        self.last_forwarded[cmd.robot_id] = now
        self.counts["forwarded" if self.link.connected else "unsent (port down)"] += 1
        return True

    def refused(self, error: schemas.SchemaError, key: str) -> None:
        """A command payload dropped by the bus (comms/schemas.py Receiver) before it reached on_command."""
        with self._lock:
            self.counts[f"refused ({error.reason})"] += 1
            self._safety(f"refused {key}", ALL, f"command on {key} refused: {error}")

    # ---- supervisor decisions ---------------------------------------------------------
    def on_event(self, event: schemas.Event) -> None:
        with self._lock:
            if event.kind in CONTROL_EVENTS and event.source not in CONTROL_SOURCES:
                self.counts[f"ignored {event.kind.name} (from {event.source})"] += 1
                return
            if event.kind == EventKind.START:
                start = EpisodeStart.of(event)
                if start is not None:
                    if start != self.start:  # its repeats change nothing
                        self.start = start
                        self.last_forwarded.clear()  # a new episode's first command is not "too fast"
                        self.stopped.clear()
                elif event.robot_id == ALL:
                    self.stopped.clear()
                else:
                    self.stopped.pop(event.robot_id, None)
            elif event.kind in (EventKind.STOP, EventKind.CAPTURE, EventKind.ESTOP):
                self.estopped |= event.kind == EventKind.ESTOP
                everyone = event.kind == EventKind.CAPTURE  # capture stops every robot; robot_id names the capturer
                self.stop(ALL if everyone else event.robot_id, event.text or event.kind.name)

    def stop(self, robot_id: int = ALL, reason: str = "stop") -> None:
        """RF STOP to one robot (or every robot) now; its commands are held until START."""
        with self._lock:
            targets = self.team.ids if robot_id == ALL else (robot_id,)
            for i in targets:
                self.stopped[i] = reason
                self.last_command[i] = (0.0, 0.0)
            if robot_id == ALL:
                self.link.stop()
            elif robot_id in self.address:
                self.link.stop(self.address[robot_id])

    # ---- telemetry --------------------------------------------------------------------
    def publish_telemetry(self) -> None:
        """Ask the robots that get no command for telemetry (a robot replies to each frame), publish
        every reply not yet published, and mark robots silent for telemetry_stale_s."""
        with self._lock:
            idle = [i for i in self.team.ids if self.estopped or i in self.stopped or i not in self.last_forwarded]
        for robot in idle:
            self.link.heartbeat(self.address[robot])
        now = self.link.monotonic()  # the clock the serial link stamps replies with
        heard = dict(self.link.telemetry)
        for address, t in heard.items():
            robot = self.robot_of_address.get(address)
            if robot is None or self._published.get(robot) == t.received:
                continue
            self._published[robot] = t.received
            m = t.telemetry
            self.publish(schemas.RobotTelemetry(t.received, robot, m.omega, m.offset, m.last_seq, int(m.failsafe),
                                                m.battery))
        for robot in self.team.ids:
            t = heard.get(self.address[robot])
            silent = now - (self.started_at if t is None else t.received)
            if silent > self.telemetry_stale_s and robot not in self.stale:
                self.stale.add(robot)
                self.counts["telemetry stale"] += 1
                self.publish(schemas.Event(self.clock(), EventKind.SAFETY, robot,
                                           f"robot {robot}: telemetry stale (no reply for {silent:.2f} s)"))
            elif silent <= self.telemetry_stale_s and robot in self.stale:
                self.stale.discard(robot)
                self.publish(schemas.Event(self.clock(), EventKind.SAFETY, robot, f"robot {robot}: telemetry resumed"))

    def _safety(self, what: str, robot_id: int, text: str) -> None:
        if (what, robot_id) not in self._warned:
            self._warned.add((what, robot_id))
            self.publish(schemas.Event(self.clock(), EventKind.SAFETY, robot_id, text))

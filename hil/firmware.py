"""Simulated robot firmware and the simulated pool it drives.

`SimulatedFirmware` is one robot's radio endpoint as docs/rf-protocol.md specifies it:
it parses frames, admits only authentic, new and fresh ones (its key, the broadcast key for
STOP, the replay window, the echo and age rules on its estimate of the host's clock), applies
SET_CPG/STOP addressed to it (or a broadcast STOP), runs the failsafe timer on that estimate
and answers unicast frames with signed telemetry echoing them (also those refused as not
fresh: the host's next frame echoes the answer). Its `flash` (a dict) holds what a real robot
keeps across a reboot: the reserved block of its transmit counter. `SimulatedPool` is a
PoolWorld with a batch of one, one firmware per robot id (pursuers first, evader last) and an
injectable clock; `step(duration)` services the attached devices (the mock radio), runs the
failsafe timers and advances the world with the commands the firmwares apply.
"""

from __future__ import annotations

import threading
from collections import Counter
from typing import Callable

import numpy as np

from sharkswarm.comms import frame as rf
from sharkswarm.comms.signing import MAVLINK_EPOCH, FrameGuard, Keyring, TimestampSource, ticks
from sharkswarm.sim.world import PoolWorld, WorldConfig

from .clock import ManualClock, WallClock

DEFAULT_FAILSAFE_TIMEOUT = 1.0  # s of host clock past the last accepted SET_CPG before the tail stops
CHALLENGED = ("unsynced", "late")  # authentic, new, not fresh: answered, so that the host echoes the answer


class SimulatedFirmware:
    """One robot's firmware: command state, failsafe timer, telemetry replies; `now` is its clock (s)."""

    def __init__(self, robot_id: int, max_frequency: float, max_offset: float, keys: Keyring,
                 failsafe_timeout: float = DEFAULT_FAILSAFE_TIMEOUT, battery: float = 7.4,
                 on_command: Callable[[int, int, float, float], None] | None = None,
                 flash: dict | None = None):
        if not 0 <= robot_id <= rf.MAX_ROBOT_ID:
            raise ValueError(f"robot id must be in 0…{rf.MAX_ROBOT_ID}, got {robot_id}")
        if keys.robot(robot_id) is None:
            raise ValueError(f"the keyring has no key for robot {robot_id}")
        self.robot_id = robot_id
        self.keys = keys.only(robot_id)
        self.max_frequency, self.max_offset = max_frequency, max_offset
        self.failsafe_timeout = failsafe_timeout
        self.battery = battery  # V
        self.on_command = on_command  # called (robot_id, seq, ω, b) for every applied SET_CPG
        self.flash = flash if flash is not None else {}
        self.reboot()

    def reboot(self) -> None:
        """Power-cycle: RAM state is lost (tail still, IDLE, no estimate of the host clock), `flash` is kept."""
        self.decoder = rf.StreamDecoder()
        self.guard = FrameGuard(self.robot_id, self.keys)
        self.tx_clock = TimestampSource.for_robot(self.flash)
        self.omega = 0.0  # applied ω, Hz
        self.offset = 0.0  # applied b, rad
        self.state = rf.Failsafe.IDLE
        self.last_seq = 0
        self.last_command_time: float | None = None  # robot clock (s) of the last accepted SET_CPG
        self._command: rf.Frame | None = None  # the last accepted SET_CPG: the failsafe runs from its timestamp
        self._tx_seq = 0

    @property
    def rejected(self) -> Counter:
        """Frames dropped, by reason: the codec's (framing, CRC, …) and the guard's (MAC, replay, …)."""
        return self.decoder.rejected + self.guard.rejected

    @property
    def command(self) -> tuple[float, float]:
        return self.omega, self.offset

    def receive(self, data: bytes, now: float) -> bytes:
        """Handle received radio bytes at time `now`; returns the reply bytes (telemetry)."""
        replies = []
        for f in self.decoder.feed(data):
            verdict = self.guard.verdict(f, ticks(now))
            if verdict is None:
                self._apply(f, now)
            elif verdict not in CHALLENGED:
                continue
            if f.dst == self.robot_id:  # broadcasts get no reply: the robots would collide
                replies.append(self.telemetry(f, now))
        return b"".join(replies)

    def _apply(self, f: rf.Frame, now: float) -> None:
        if isinstance(f.msg, rf.SetCpg):
            self.omega = min(max(f.msg.omega, 0.0), self.max_frequency)
            self.offset = min(max(f.msg.offset, -self.max_offset), self.max_offset)
            self.state = rf.Failsafe.ACTIVE
            self.last_command_time, self._command = now, f
            if self.on_command:
                self.on_command(self.robot_id, f.seq, self.omega, self.offset)
        elif isinstance(f.msg, rf.Stop):
            self._halt(rf.Failsafe.STOPPED)
        self.last_seq = f.seq

    def tick(self, now: float) -> None:
        """Run the failsafe timer: the host clock (as estimated) failsafe_timeout past the last SET_CPG's
        timestamp → tail stops."""
        if self.state == rf.Failsafe.ACTIVE:
            host = self.guard.host_clock(self._command.link_id, ticks(now))
            if host - self._command.timestamp >= ticks(self.failsafe_timeout):
                self._halt(rf.Failsafe.TRIPPED)

    def telemetry(self, answering: rf.Frame, now: float) -> bytes:
        """The TELEMETRY frame answering `answering` (echoing its timestamp, on its link): the applied
        command, last sequence number, state and battery."""
        self._tx_seq = (self._tx_seq + 1) & 0xFFFF
        msg = rf.Telemetry(self.omega, self.offset, self.last_seq, self.state, self.battery)
        f = rf.Frame(answering.src, self.robot_id, self._tx_seq, msg, answering.link_id, self.tx_clock.next(),
                     answering.timestamp)
        self.guard.sent(f, ticks(now))
        return rf.encode(f, self.keys.robot(self.robot_id))

    def _halt(self, state: rf.Failsafe) -> None:
        self.omega = self.offset = 0.0
        self.state = state


class SimulatedPool:
    """PoolWorld (B = 1) + one SimulatedFirmware per robot + a clock.

    With the default ManualClock, `step(duration)` moves time on at once (tests need not
    sleep); `start()` instead steps in real time on a WallClock in a background thread.
    `keys` are the robots' RF keys (default: fresh random ones, in `self.keys` for the host).
    """

    def __init__(self, config: WorldConfig | None = None, seed: int = 0, clock=None,
                 failsafe_timeout: float = DEFAULT_FAILSAFE_TIMEOUT, evader=None,
                 on_command: Callable[[int, int, float, float], None] | None = None,
                 keys: Keyring | None = None):
        self.world = PoolWorld(config, batch_size=1, evader=evader)
        self.world.reset(seed)
        self.clock = clock or ManualClock()
        cfg = self.world.config
        profiles = [cfg.pursuer_profile] * cfg.n_pursuers + [cfg.evader_profile]
        self.keys = keys or Keyring.generate(range(len(profiles)))
        self.robots = [SimulatedFirmware(i, p.max_frequency, p.max_offset, self.keys, failsafe_timeout,
                                         on_command=on_command) for i, p in enumerate(profiles)]
        self.time = 0.0  # s of simulated pool time
        self._devices: list[Callable[[float], None]] = []
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self.lock = threading.Lock()  # held during a step; take it to read the world from another thread

    def host_wall(self) -> float:
        """A host wall clock (s since the Unix epoch) on the pool's clock: `SerialLink(…, wall=pool.host_wall)`
        is a host whose timestamps advance with the simulated time the robots run on."""
        return MAVLINK_EPOCH + self.clock.now()

    def attach(self, service: Callable[[float], None]) -> None:
        """Call `service(now)` at the start of every step (the mock radio registers here)."""
        self._devices.append(service)

    def commands(self) -> np.ndarray:
        """The applied CPG commands (1, R, 2) = (ω Hz, b rad)."""
        return np.array([[fw.command for fw in self.robots]], dtype=np.float64)

    def step(self, duration: float) -> np.ndarray:
        """Service devices, run failsafe timers, hold the applied commands for `duration` s.

        Returns the world's capture credit (1, N)."""
        with self.lock:
            now = self.clock.now()
            for service in self._devices:
                service(now)
            for fw in self.robots:
                fw.tick(now)
            credit = self.world.advance(self.commands(), duration)
            self.time += duration
        self.clock.sleep(duration)
        return credit

    def start(self, period: float = 0.01) -> None:
        """Step in real time every `period` s in a background thread (switches to the wall clock)."""
        if self._thread is not None:
            return
        self.clock = WallClock()
        self._running.set()
        self._thread = threading.Thread(target=self._run, args=(period,), name="simulated-pool", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the background thread started by start()."""
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def _run(self, period: float) -> None:
        while self._running.is_set():
            self.step(period)

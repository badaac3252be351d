"""Host side of the RF link on pyserial: signed commands out, authenticated telemetry in, reconnects.

`SerialLink(url, keys)` takes a device path or a pyserial URL (socket://, loop://, …) and
the pool's RF keyring: every frame it writes is signed (the robot's key; the broadcast key
for STOP, the only broadcast it sends) with a fresh timestamp and echoes the latest telemetry
accepted from its robot, and it keeps only telemetry that passes its FrameGuard: authentic,
new, and echoing one of its frames of the last 0.5 s (rejections counted by reason in
`rejected`). A background thread (start()/close(), or call poll() yourself) reads and decodes
frames, keeps the latest telemetry per robot, repeats every robot's current command each
`repeat_period` (docs/rf-protocol.md, "Command repeat policy") and at once to a robot whose
telemetry says it refused a frame as not fresh, and, when the port fails or disappears, logs
it and reopens it with exponential back-off.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

import serial

from collections import Counter
from pathlib import Path
from typing import Callable

from . import frame as rf
from .signing import MAVLINK_EPOCH, FileStore, FrameGuard, Keyring, TimestampSource, ticks

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReceivedTelemetry:
    """The latest telemetry of one robot and when it arrived (the link's monotonic clock, s)."""

    received: float
    seq: int
    telemetry: rf.Telemetry


class SerialLink:
    """The host's radio port; thread-safe.

    `state_path`: a file that keeps the reserved transmit timestamp across host restarts
    (docs/rf-protocol.md, "Timestamps"); without it the timestamps still never repeat as long
    as the wall clock does not step back past them. `wall`: the host's clock (s since the Unix
    epoch) for its timestamps and for the age of the frames telemetry echoes; `monotonic`: its
    clock (s) for the repeat schedule, the reconnect back-off and the telemetry's `received`.
    """

    def __init__(self, url: str, keys: Keyring, baudrate: int = 115200, host_id: int = rf.HOST_ID,
                 repeat_period: float = 0.1, backoff_initial: float = 0.05, backoff_max: float = 2.0,
                 read_timeout: float = 0.01, link_id: int = 0, state_path: str | Path | None = None,
                 wall: Callable[[], float] = time.time, monotonic: Callable[[], float] = time.monotonic):
        self.url, self.baudrate, self.host_id, self.monotonic = url, baudrate, host_id, monotonic
        self.keys, self.link_id = keys, link_id
        self.repeat_period = repeat_period
        self.backoff_initial, self.backoff_max = backoff_initial, backoff_max
        self.read_timeout = read_timeout
        store = FileStore(state_path) if state_path is not None else None
        self.clock = TimestampSource(store, f"tx/{link_id}", wall)
        self.guard = FrameGuard(host_id, keys, host_id, link_id)
        self.decoder = rf.StreamDecoder()
        self.telemetry: dict[int, ReceivedTelemetry] = {}
        self.reconnects = 0  # successful opens after the first
        self.unsent = 0  # frames that could not be written (port down)
        self._port: serial.SerialBase | None = None
        self._opened_once = False
        self._down_logged = False  # the current outage was logged; later retries log at debug
        self._backoff = backoff_initial
        self._next_open = 0.0
        self._seq = 0  # one counter for the link, so a robot's last_seq names one frame; the first is 1 (a
        # robot reports last_seq 0 until it accepts one, so a refused first frame reads as refused)
        self._targets: dict[int, rf.SetCpg] = {}
        self._next_repeat = 0.0
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._open = threading.Event()  # set while the port is open: wait_connected() waits on it
        self._thread: threading.Thread | None = None

    # ---- commands -------------------------------------------------------------------
    def set_command(self, robot_id: int, omega: float, offset: float) -> None:
        """Make (ω Hz, b rad) robot `robot_id`'s command: sent now and repeated every repeat_period."""
        msg = rf.SetCpg(omega, offset)
        self._key(robot_id, msg)
        rf.signed_bytes(rf.Frame(robot_id, self.host_id, 0, msg))  # validate before storing
        with self._lock:
            if not self._targets:  # the repetition schedule starts with the first command
                self._next_repeat = self.monotonic() + self.repeat_period
            self._targets[robot_id] = msg
            self.send(robot_id, msg)

    def stop(self, robot_id: int = rf.BROADCAST_ID, repeats: int = 3) -> None:
        """Send STOP (to every robot by default) `repeats` times and stop repeating its command."""
        with self._lock:
            if robot_id == rf.BROADCAST_ID:
                self._targets.clear()
            else:
                self._targets.pop(robot_id, None)
            for _ in range(repeats):
                self.send(robot_id, rf.Stop())

    def heartbeat(self, robot_id: int) -> int | None:
        """Ask robot `robot_id` for telemetry; returns the frame's sequence number."""
        return self.send(robot_id, rf.Heartbeat())

    def send(self, dst: int, msg: rf.Message) -> int | None:
        """Write one signed frame to `dst`, echoing the latest telemetry accepted from it; returns its
        sequence number, None if the port is down."""
        with self._lock:
            key = self._key(dst, msg)
            seq = self._seq = (self._seq + 1) & 0xFFFF
            frame = rf.Frame(dst, self.host_id, seq, msg, self.link_id, self.clock.next(),
                             self.guard.window.last(dst, self.link_id))
            data = rf.encode(frame, key)
            if not self._ensure_open():
                self.unsent += 1
                return None
            try:
                self._port.write(data)
            except (serial.SerialException, OSError) as err:
                self._lost(err)
                self.unsent += 1
                return None
            self.guard.sent(frame, self.host_ticks())
            return seq

    def host_ticks(self) -> int:
        """The host's clock in ticks since the timestamps' epoch: what its guard judges telemetry by."""
        return ticks(self.clock.wall() - MAVLINK_EPOCH)

    def _key(self, dst: int, msg: rf.Message) -> bytes:
        if dst == rf.BROADCAST_ID:
            if not isinstance(msg, rf.Stop):
                raise ValueError(f"only STOP may be broadcast (robots reject a broadcast {type(msg).__name__})")
            return self.keys.broadcast
        key = self.keys.robot(dst)
        if key is None:
            raise ValueError(f"no RF key for robot {dst}: its frames could not be signed "
                             f"(keys for {list(self.keys.robot_ids)})")
        return key

    # ---- receiving ------------------------------------------------------------------
    @property
    def rejected(self) -> Counter:
        """Received frames dropped, by reason (docs/rf-protocol.md): codec and authentication."""
        return self.decoder.rejected + self.guard.rejected

    def poll(self) -> list[rf.Frame]:
        """One iteration: (re)open if due, repeat commands if due, read and decode what arrived."""
        with self._lock:
            now = self.monotonic()
            if self._targets and now >= self._next_repeat:
                self._next_repeat = now + self.repeat_period
                for robot_id, msg in list(self._targets.items()):
                    self.send(robot_id, msg)
            if not self._ensure_open():
                port = None
            else:
                port = self._port
        if port is None:
            self._stop.wait(self.read_timeout)
            return []
        try:
            data = port.read(max(1, port.in_waiting))
        except (serial.SerialException, OSError, TypeError) as err:
            with self._lock:
                self._lost(err)
            return []
        with self._lock:
            frames = [f for f in self.decoder.feed(data) if self.guard.admit(f, self.host_ticks())] if data else []
        now = self.monotonic()
        for f in frames:
            self.telemetry[f.src] = ReceivedTelemetry(now, f.seq, f.msg)
            self._resend_refused(f)
        return frames

    def _resend_refused(self, f: rf.Frame) -> None:
        """A robot that answered a frame without accepting it (not fresh to it: rebooted, or its estimate of
        the host clock ahead) gets its current command again at once, echoing that answer."""
        with self._lock:
            asked = self.guard.answered(f)
            if asked is not None and asked.seq != f.msg.last_seq and f.src in self._targets:
                self.send(f.src, self._targets[f.src])

    # ---- lifecycle ------------------------------------------------------------------
    def start(self) -> "SerialLink":
        """Run poll() in a background thread until close()."""
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name=f"serial-link {self.url}", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        """Stop the thread and close the port."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        with self._lock:
            if self._port is not None:
                self._port.close()
                self._port = None
                self._open.clear()

    @property
    def connected(self) -> bool:
        return self._port is not None

    def wait_connected(self, timeout: float) -> bool:
        """Block until the port is open (the background thread opens it) or `timeout` s have passed; whether
        it is open."""
        return self._open.wait(timeout)

    def __enter__(self) -> "SerialLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.poll()

    def _ensure_open(self) -> bool:
        if self._port is not None:
            return True
        now = self.monotonic()
        if now < self._next_open:
            return False
        try:
            port = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=self.read_timeout,
                                         write_timeout=1.0)
        except (serial.SerialException, OSError, ValueError) as err:
            (log.debug if self._down_logged else log.warning)(
                "serial link %s: cannot open (%s); retrying in %.2f s", self.url, err, self._backoff)
            self._down_logged = True
            self._next_open = now + self._backoff
            self._backoff = min(2.0 * self._backoff, self.backoff_max)
            return False
        if self._opened_once:
            self.reconnects += 1
            log.warning("serial link %s: reconnected", self.url)
        self._opened_once = True
        self._down_logged = False
        self._backoff = self.backoff_initial
        self._port = port
        self._open.set()
        port.write(b"\x00")  # end whatever partial frame the far end holds
        return True

    def _lost(self, err: Exception) -> None:
        log.warning("serial link %s: port lost (%s); reconnecting", self.url, err)
        try:
            self._port.close()
        except Exception:  # noqa: BLE001 - the port is already broken
            pass
        self._port = None
        self._open.clear()
        self._down_logged = True
        self._next_open = self.monotonic() + self._backoff
        self._backoff = min(2.0 * self._backoff, self.backoff_max)

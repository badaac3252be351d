"""Mock radio: a pty pair whose far end is the simulated firmware of every robot.

The host opens `MockRadio.port` with pyserial (or SerialLink). Each 0x00-terminated
packet the host writes goes through an independent fault channel per robot (drop, bit
errors, Gilbert–Elliott burst loss, latency) to that robot's SimulatedFirmware; its
telemetry comes back through the same kind of channel. The radio is serviced by the
SimulatedPool it is attached to, on the pool's clock. `mitm` puts a man in the middle in
front of the robots (tests): he may hold, drop and release genuine frames at will.
"""

from __future__ import annotations

import collections
import errno
import os
import tty
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Callable

import numpy as np

from .. import fields
from ..fields import NonNegativeFloat, Probability, Range
from .firmware import SimulatedPool

MAX_PENDING = 4096  # bytes buffered from the host without a delimiter before they are dropped


@dataclass(frozen=True)
class FaultModel:
    """Per-packet faults of one radio direction; rates are probabilities, latency in s."""

    drop_rate: Probability = 0.0  # independent packet loss
    bit_error_rate: Probability = 0.0  # each bit flipped independently
    burst_rate: Probability = 0.0  # probability per packet that a loss burst starts
    burst_length: Annotated[float, Range(ge=1)] = 5.0  # mean packets lost per burst
    latency: NonNegativeFloat = 0.0  # s, one way

    def __post_init__(self) -> None:
        fields.check(self, "fault model")


class FaultChannel:
    """One direction to or from one robot: applies a FaultModel packet by packet."""

    def __init__(self, faults: FaultModel, rng: np.random.Generator):
        self.faults, self.rng = faults, rng
        self.in_burst = False
        self.sent = self.lost = self.corrupted = 0

    def transmit(self, packet: bytes) -> bytes | None:
        """The packet as received, or None if it was lost."""
        f = self.faults
        self.sent += 1
        if self.in_burst:
            self.in_burst = self.rng.random() >= 1.0 / f.burst_length
        elif f.burst_rate and self.rng.random() < f.burst_rate:
            self.in_burst = True
        if self.in_burst or (f.drop_rate and self.rng.random() < f.drop_rate):
            self.lost += 1
            return None
        if f.bit_error_rate:
            n_bits = 8 * len(packet)
            flips = self.rng.binomial(n_bits, f.bit_error_rate)
            if flips:
                self.corrupted += 1
                data = bytearray(packet)
                for bit in self.rng.choice(n_bits, size=flips, replace=False):
                    data[bit >> 3] ^= 1 << (bit & 7)
                return bytes(data)
        return packet


class MockRadio:
    """The pty-backed radio of a SimulatedPool.

    `port` is the host-side device path (a stable symlink if `link_path` is given, so a
    host can reconnect after `unplug()` / `plug()`). `cut()` loses every packet in both
    directions until `restore()`. `mitm(now, robot index, packets arriving now)` returns the
    packets that robot receives now instead (None: no man in the middle).
    """

    def __init__(self, pool: SimulatedPool, downlink: FaultModel = FaultModel(), uplink: FaultModel | None = None,
                 seed: int = 0, link_path: str | os.PathLike | None = None):
        self.pool = pool
        rng = np.random.default_rng(seed)
        uplink = downlink if uplink is None else uplink
        self.down = [FaultChannel(downlink, rng) for _ in pool.robots]
        self.up = [FaultChannel(uplink, rng) for _ in pool.robots]
        self.link_path = Path(link_path) if link_path is not None else None
        self.is_cut = False
        self.mitm: Callable[[float, int, list[bytes]], list[bytes]] | None = None
        self._pending = bytearray()
        self._to_robots: collections.deque = collections.deque()  # (due time, robot index, bytes)
        self._to_host: collections.deque = collections.deque()  # (due time, bytes)
        self._master: int | None = None
        self.device = ""
        self.plug()
        pool.attach(self.service)

    @property
    def port(self) -> str:
        """The path the host opens with pyserial."""
        return str(self.link_path) if self.link_path is not None else self.device

    def plug(self) -> None:
        """Create the pty (again) and point link_path at it."""
        if self._master is not None:
            return
        master, slave = os.openpty()
        tty.setraw(slave)
        self.device = os.ttyname(slave)
        os.close(slave)
        os.set_blocking(master, False)
        self._master = master
        if self.link_path is not None:
            tmp = self.link_path.with_name(self.link_path.name + ".tmp")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(self.device)
            tmp.replace(self.link_path)

    def unplug(self) -> None:
        """Remove the port as a USB radio dongle would disappear: the host's reads fail."""
        if self._master is None:
            return
        os.close(self._master)
        self._master = None
        if self.link_path is not None:
            self.link_path.unlink(missing_ok=True)
        self._pending.clear()
        self._to_host.clear()

    def close(self) -> None:
        self.unplug()

    def cut(self) -> None:
        self.is_cut = True

    def restore(self) -> None:
        self.is_cut = False

    def service(self, now: float) -> None:
        """Move bytes host → robots and robots → host whose time has come (called by the pool)."""
        for packet in self._read_host_packets():
            for i, channel in enumerate(self.down):
                rx = None if self.is_cut else channel.transmit(packet)
                if rx is not None:
                    self._to_robots.append((now + channel.faults.latency, i, rx))
        arrived: list[list[bytes]] = [[] for _ in self.pool.robots]
        while self._to_robots and self._to_robots[0][0] <= now:
            _, i, data = self._to_robots.popleft()
            arrived[i].append(data)
        for i, packets in enumerate(arrived):
            for data in packets if self.mitm is None else self.mitm(now, i, packets):
                reply = self.pool.robots[i].receive(data, now)
                if reply:
                    rx = None if self.is_cut else self.up[i].transmit(reply)
                    if rx is not None:
                        self._to_host.append((now + self.up[i].faults.latency, rx))
        while self._to_host and self._to_host[0][0] <= now:
            self._write_host(self._to_host.popleft()[1])

    def _read_host_packets(self) -> list[bytes]:
        if self._master is None:
            return []
        while True:
            try:
                chunk = os.read(self._master, 4096)
            except BlockingIOError:
                break
            except OSError as err:  # EIO: no host has the port open
                if err.errno != errno.EIO:
                    raise
                break
            if not chunk:
                break
            self._pending += chunk
        *packets, rest = bytes(self._pending).split(b"\x00")
        self._pending = bytearray(rest[-MAX_PENDING:])
        return [p + b"\x00" for p in packets]

    def _write_host(self, data: bytes) -> None:
        if self._master is None:
            return
        try:
            os.write(self._master, data)
        except (BlockingIOError, OSError):
            pass  # host not reading or gone: the radio drops it, as a real one would

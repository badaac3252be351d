"""RF frame codec: the host ↔ robot serial protocol of docs/rf-protocol.md.

A frame is header + payload + CRC-32, COBS-encoded and terminated by one 0x00 byte, so
a receiver resynchronises at the next 0x00 after any garbage. Numbers are fixed-point
little-endian integers on the wire; the message classes here hold SI values
(ω in Hz, b in rad, battery in V) and quantise on encode.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections import Counter
from dataclasses import dataclass
from enum import IntEnum

PROTOCOL_VERSION = 1
BROADCAST_ID = 0xFF
HOST_ID = 0xF0
MAX_ROBOT_ID = 0xEF  # robot ids 0 … 239; 0xF0 … 0xFE reserved for hosts
MAX_RAW_SIZE = 32  # header + payload + CRC, before COBS
MAX_WIRE_SIZE = MAX_RAW_SIZE + 2  # COBS adds one byte per ≤ 254; plus the 0x00 delimiter
HEADER = struct.Struct("<BBBHB")  # version, dst, src, seq, type
CRC = struct.Struct("<I")
MIN_RAW_SIZE = HEADER.size + CRC.size

OMEGA_SCALE = 1000.0  # ω: u16 in mHz
OFFSET_SCALE = 1000.0  # b: i16 in mrad
BATTERY_SCALE = 1000.0  # battery: u16 in mV


class MsgType(IntEnum):
    SET_CPG = 0x01
    STOP = 0x02
    HEARTBEAT = 0x03
    TELEMETRY = 0x81


class Failsafe(IntEnum):
    """Robot-side command state reported in telemetry."""

    IDLE = 0  # no command since power-up: tail still
    ACTIVE = 1  # following the last SET_CPG
    STOPPED = 2  # a STOP command stopped the tail
    TRIPPED = 3  # no valid command within the failsafe timeout: tail stopped


class FrameError(ValueError):
    """A received frame was rejected; `reason` is one of REJECT_REASONS."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


REJECT_REASONS = ("cobs", "length", "crc", "version", "type", "payload")


def _fixed(value: float, scale: float, lo: int, hi: int, name: str) -> int:
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    q = round(value * scale)
    if not lo <= q <= hi:
        raise ValueError(f"{name} = {value!r} outside the wire range [{lo / scale}, {hi / scale}]")
    return q


@dataclass(frozen=True)
class SetCpg:
    """Host → robot: hold tail-beat frequency `omega` (Hz, ≥ 0) and tail offset `offset` (rad)."""

    omega: float
    offset: float
    TYPE = MsgType.SET_CPG
    LAYOUT = struct.Struct("<Hh")

    def pack(self) -> bytes:
        return self.LAYOUT.pack(_fixed(self.omega, OMEGA_SCALE, 0, 0xFFFF, "omega"),
                                _fixed(self.offset, OFFSET_SCALE, -0x7FFF, 0x7FFF, "offset"))

    @classmethod
    def unpack(cls, data: bytes) -> "SetCpg":
        w, b = cls.LAYOUT.unpack(data)
        if b == -0x8000:
            raise FrameError("payload")
        return cls(w / OMEGA_SCALE, b / OFFSET_SCALE)


class _NoPayload:
    """A message whose type says everything: an empty payload."""

    LAYOUT = struct.Struct("<")

    def pack(self) -> bytes:
        return b""

    @classmethod
    def unpack(cls, data: bytes):
        return cls()


@dataclass(frozen=True)
class Stop(_NoPayload):
    """Host → robot: stop the tail now (ω = 0, b = 0) until the next SET_CPG."""

    TYPE = MsgType.STOP


@dataclass(frozen=True)
class Heartbeat(_NoPayload):
    """Host → robot: link check; the robot answers with telemetry. Does not feed the failsafe."""

    TYPE = MsgType.HEARTBEAT


@dataclass(frozen=True)
class Telemetry:
    """Robot → host: the applied ω (Hz) and b (rad), the last valid sequence number, state, battery (V)."""

    omega: float
    offset: float
    last_seq: int
    failsafe: Failsafe
    battery: float
    TYPE = MsgType.TELEMETRY
    LAYOUT = struct.Struct("<HhHBH")

    def pack(self) -> bytes:
        if not 0 <= self.last_seq <= 0xFFFF:
            raise ValueError(f"last_seq must be a u16, got {self.last_seq!r}")
        return self.LAYOUT.pack(_fixed(self.omega, OMEGA_SCALE, 0, 0xFFFF, "omega"),
                                _fixed(self.offset, OFFSET_SCALE, -0x7FFF, 0x7FFF, "offset"),
                                self.last_seq, int(Failsafe(self.failsafe)),
                                _fixed(self.battery, BATTERY_SCALE, 0, 0xFFFF, "battery"))

    @classmethod
    def unpack(cls, data: bytes) -> "Telemetry":
        w, b, seq, state, mv = cls.LAYOUT.unpack(data)
        if b == -0x8000 or state > max(Failsafe):
            raise FrameError("payload")
        return cls(w / OMEGA_SCALE, b / OFFSET_SCALE, seq, Failsafe(state), mv / BATTERY_SCALE)


Message = SetCpg | Stop | Heartbeat | Telemetry
MESSAGES = {m.TYPE: m for m in (SetCpg, Stop, Heartbeat, Telemetry)}


@dataclass(frozen=True)
class Frame:
    """One RF frame: destination and source ids, 16-bit sequence number, message."""

    dst: int
    src: int
    seq: int
    msg: Message
    version: int = PROTOCOL_VERSION


# ---- COBS ---------------------------------------------------------------------------
def cobs_encode(raw: bytes) -> bytes:
    """COBS-encode `raw` (≤ 253 bytes, so no 0xFF blocks are needed); the result has no 0x00."""
    if len(raw) > 253:
        raise ValueError("frame too long for single-block COBS")
    return b"".join(bytes((len(chunk) + 1,)) + chunk for chunk in raw.split(b"\x00"))


def cobs_decode(data: bytes) -> bytes:
    """Invert cobs_encode (delimiter already stripped); FrameError('cobs') if not valid COBS."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        end = i + code
        if code == 0 or end > n or 0 in data[i + 1:end]:
            raise FrameError("cobs")
        out += data[i + 1:end]
        i = end
        if i < n:
            out.append(0)
    return bytes(out)


# ---- frames -------------------------------------------------------------------------
def encode(frame: Frame) -> bytes:
    """The wire bytes of `frame`: COBS(header + payload + CRC-32 LE) + 0x00."""
    for name in ("dst", "src"):
        if not 0 <= getattr(frame, name) <= 0xFF:
            raise ValueError(f"{name} must be a byte, got {getattr(frame, name)!r}")
    if not 0 <= frame.seq <= 0xFFFF:
        raise ValueError(f"seq must be a u16, got {frame.seq!r}")
    body = HEADER.pack(frame.version, frame.dst, frame.src, frame.seq, frame.msg.TYPE) + frame.msg.pack()
    return cobs_encode(body + CRC.pack(zlib.crc32(body))) + b"\x00"


def decode(data: bytes) -> Frame:
    """Decode one frame's COBS bytes (with or without its trailing 0x00); raises FrameError."""
    if data.endswith(b"\x00"):
        data = data[:-1]
    if not data or len(data) > MAX_WIRE_SIZE - 1:
        raise FrameError("length")
    raw = cobs_decode(data)
    if not MIN_RAW_SIZE <= len(raw) <= MAX_RAW_SIZE:
        raise FrameError("length")
    body = raw[:-CRC.size]
    if zlib.crc32(body) != CRC.unpack_from(raw, len(body))[0]:
        raise FrameError("crc")
    version, dst, src, seq, mtype = HEADER.unpack_from(body)
    if version != PROTOCOL_VERSION:
        raise FrameError("version")
    cls = MESSAGES.get(mtype)
    if cls is None:
        raise FrameError("type")
    payload = body[HEADER.size:]
    if len(payload) != cls.LAYOUT.size:
        raise FrameError("payload")
    return Frame(dst, src, seq, cls.unpack(payload), version)


class StreamDecoder:
    """Splits a byte stream at 0x00 delimiters and decodes the frames in it.

    Garbage and corrupted frames are dropped and counted in `rejected` (by reason); the
    decoder is back in sync at the first delimiter after them. Chunks longer than a
    frame are discarded without buffering them.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._overflow = False
        self.frames = 0
        self.rejected: Counter[str] = Counter()

    def feed(self, data: bytes) -> list[Frame]:
        """Feed received bytes; returns the valid frames completed by them, in order."""
        out = []
        parts = bytes(data).split(b"\x00")
        for k, part in enumerate(parts):
            last = k == len(parts) - 1
            if not self._overflow:
                self._buf += part
                if len(self._buf) > MAX_WIRE_SIZE - 1:
                    self._overflow = True
                    self._buf.clear()
            if last:
                break
            if self._overflow:
                self.rejected["length"] += 1
            elif self._buf:
                try:
                    out.append(decode(bytes(self._buf)))
                    self.frames += 1
                except FrameError as err:
                    self.rejected[err.reason] += 1
            self._buf.clear()
            self._overflow = False
        return out

"""RF frame codec: the host ↔ robot serial protocol of docs/rf-protocol.md (version 3, signed).

A frame is header + payload + signature + CRC-32, COBS-encoded and terminated by one 0x00
byte, so a receiver resynchronises at the next 0x00 after any garbage. The signature is
a link id, a 48-bit timestamp, a 48-bit echo (the timestamp of the peer's frame this one
answers) and HMAC-SHA256 truncated to 48 bits over header, payload, link id, timestamp and
echo (in the manner of MAVLink 2 signing). `decode` checks the framing and the CRC; whether
the MAC, the sender, the timestamp and the echo are acceptable is the receiver's decision
(comms/signing.py). Numbers are fixed-point little-endian integers on
the wire; the message classes here hold SI values (ω in Hz, b in rad, battery in V) and
quantise on encode.
"""

from __future__ import annotations

import hmac
import math
import struct
import zlib
from collections import Counter
from dataclasses import dataclass
from enum import IntEnum

PROTOCOL_VERSION = 3
UNSIGNED_VERSION = 1  # the unsigned protocol of before: rejected as "unsigned" (version 2, without echo: "version")
BROADCAST_ID = 0xFF
HOST_ID = 0xF0
MAX_ROBOT_ID = 0xEF  # robot ids 0 … 239; 0xF0 … 0xFE reserved for hosts
MAX_RAW_SIZE = 48  # header + payload + signature + CRC, before COBS (longest today: 38)
MAX_WIRE_SIZE = MAX_RAW_SIZE + 2  # COBS adds one byte per ≤ 254; plus the 0x00 delimiter
HEADER = struct.Struct("<BBBHB")  # version, dst, src, seq, type
TIMESTAMP_SIZE = 6  # u48 little-endian
MAC_SIZE = 6  # HMAC-SHA256 truncated to 48 bits
SIGNATURE_SIZE = 1 + 2 * TIMESTAMP_SIZE + MAC_SIZE  # link id, timestamp, echo, MAC
MAX_TIMESTAMP = (1 << 48) - 1
KEY_SIZE = 32  # bytes of a secret key
CRC = struct.Struct("<I")
MIN_RAW_SIZE = HEADER.size + SIGNATURE_SIZE + CRC.size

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


CODEC_REASONS = ("length", "cobs", "crc", "unsigned", "version", "type", "payload")  # checked by decode, in order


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
    """One RF frame: destination and source ids, 16-bit sequence number, message and signature.

    `timestamp` is the sender's 48-bit counter (never repeats for a key and link id), `echo`
    the timestamp of the peer's frame this one answers (0: none), `mac` the 6-byte MAC: filled
    by decode, computed by encode (a value given to encode is ignored).
    """

    dst: int
    src: int
    seq: int
    msg: Message
    link_id: int = 0
    timestamp: int = 0
    echo: int = 0
    mac: bytes = b""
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
def signed_bytes(frame: Frame) -> bytes:
    """What the MAC covers: header + payload + link id + timestamp + echo (validates every field)."""
    for name in ("dst", "src", "link_id", "version"):
        if not 0 <= getattr(frame, name) <= 0xFF:
            raise ValueError(f"{name} must be a byte, got {getattr(frame, name)!r}")
    if not 0 <= frame.seq <= 0xFFFF:
        raise ValueError(f"seq must be a u16, got {frame.seq!r}")
    for name in ("timestamp", "echo"):
        if not 0 <= getattr(frame, name) <= MAX_TIMESTAMP:
            raise ValueError(f"{name} must be a u48, got {getattr(frame, name)!r}")
    return (HEADER.pack(frame.version, frame.dst, frame.src, frame.seq, frame.msg.TYPE) + frame.msg.pack()
            + bytes((frame.link_id,)) + frame.timestamp.to_bytes(TIMESTAMP_SIZE, "little")
            + frame.echo.to_bytes(TIMESTAMP_SIZE, "little"))


def frame_mac(key: bytes, frame: Frame) -> bytes:
    """The frame's 48-bit MAC under `key`: HMAC-SHA256(key, signed_bytes)[:6]."""
    if len(key) != KEY_SIZE:
        raise ValueError(f"an RF key is {KEY_SIZE} bytes, got {len(key)}")
    return hmac.digest(key, signed_bytes(frame), "sha256")[:MAC_SIZE]


def mac_matches(key: bytes, frame: Frame) -> bool:
    """Whether `frame.mac` is the MAC of `frame` under `key` (constant-time comparison)."""
    return hmac.compare_digest(frame_mac(key, frame), frame.mac)


def encode(frame: Frame, key: bytes) -> bytes:
    """The wire bytes of `frame` signed with `key`: COBS(header + payload + signature + CRC-32 LE) + 0x00."""
    body = signed_bytes(frame) + frame_mac(key, frame)
    return cobs_encode(body + CRC.pack(zlib.crc32(body))) + b"\x00"


def decode(data: bytes) -> Frame:
    """Decode one frame's COBS bytes (with or without its trailing 0x00); raises FrameError.

    Checks framing, CRC, version, type and payload (CODEC_REASONS, in that order); the MAC
    is returned in `Frame.mac`, unverified: the receiver checks it with the sender's key."""
    if data.endswith(b"\x00"):
        data = data[:-1]
    if not data or len(data) > MAX_WIRE_SIZE - 1:
        raise FrameError("length")
    raw = cobs_decode(data)
    if not HEADER.size + CRC.size <= len(raw) <= MAX_RAW_SIZE:
        raise FrameError("length")
    body = raw[:-CRC.size]
    if zlib.crc32(body) != CRC.unpack_from(raw, len(body))[0]:
        raise FrameError("crc")
    version, dst, src, seq, mtype = HEADER.unpack_from(body)
    if version == UNSIGNED_VERSION:
        raise FrameError("unsigned")
    if version != PROTOCOL_VERSION:
        raise FrameError("version")
    if len(raw) < MIN_RAW_SIZE:
        raise FrameError("length")
    cls = MESSAGES.get(mtype)
    if cls is None:
        raise FrameError("type")
    payload, signature = body[HEADER.size:-SIGNATURE_SIZE], body[-SIGNATURE_SIZE:]
    if len(payload) != cls.LAYOUT.size:
        raise FrameError("payload")
    timestamp, echo = (int.from_bytes(signature[k:k + TIMESTAMP_SIZE], "little") for k in (1, 1 + TIMESTAMP_SIZE))
    return Frame(dst, src, seq, cls.unpack(payload), signature[0], timestamp, echo, signature[-MAC_SIZE:], version)


class StreamDecoder:
    """Splits a byte stream at 0x00 delimiters and decodes the frames in it.

    Garbage and corrupted frames are dropped and counted in `rejected` (by reason); the
    decoder is back in sync at the first delimiter after them. A chunk longer than the
    longest frame is discarded as it arrives: at most MAX_WIRE_SIZE − 1 bytes are ever held,
    however long the zero-free run.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._overflow = False
        self.frames = 0
        self.rejected: Counter[str] = Counter()

    def feed(self, data: bytes) -> list[Frame]:
        """Feed received bytes; returns the valid frames completed by them, in order."""
        out = []
        view = memoryview(data)
        start, n = 0, len(view)
        while start < n:
            end = data.find(0, start)
            stop = n if end < 0 else end
            if not self._overflow:
                if len(self._buf) + stop - start > MAX_WIRE_SIZE - 1:
                    self._overflow = True
                    self._buf.clear()
                else:
                    self._buf += view[start:stop]
            if end < 0:
                break
            self._end_chunk(out)
            start = end + 1
        return out

    def _end_chunk(self, out: list[Frame]) -> None:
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

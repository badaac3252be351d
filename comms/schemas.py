"""Bus message schemas: one dataclass per message, the definition every encoding is derived from.

On the bus: fixed little-endian struct layouts, versioned, validated on receipt. Every payload
starts with the header: magic b"SK", schema version (u8), message kind (u8). SI units: s, m,
rad, m/s, Hz, V. As JSON (the run folder's bus.mcap, the Foxglove view): `to_dict` / `from_dict`
and the JSON Schema `json_schema(cls)`, all three read off the dataclass fields. `decode(payload, Kind)` raises SchemaError for a
payload that is malformed, of another version or of another kind; a `Receiver` turns
that, and a payload naming another robot than its key, into a counted, logged-once-per-source drop.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import struct
from collections import Counter
from dataclasses import dataclass
from enum import IntEnum
from typing import Callable

SCHEMA_VERSION = 1
MAGIC = b"SK"
HEADER = struct.Struct("<2sBB")
MAX_ROBOTS = 64

log = logging.getLogger(__name__)


class SchemaError(ValueError):
    """A payload that does not decode; `reason`: magic, version, kind, length, value, or key (it names
    another robot than the key it arrived on)."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


class Kind(IntEnum):
    TRACKS = 1
    COMMAND = 2
    TELEMETRY = 3
    EVENT = 4


class EventKind(IntEnum):
    START = 1
    CAPTURE = 2
    STOP = 3
    ESTOP = 4
    SAFETY = 5  # a safety intervention (wall guard, collision avoidance, …)
    READY = 6  # a node has reset for an episode (acknowledges its START)


def _finite(*values: float) -> None:
    if not all(math.isfinite(v) for v in values):
        raise SchemaError("value", "non-finite number")


def _robot(robot_id: int) -> None:
    if not 0 <= robot_id < MAX_ROBOTS:
        raise SchemaError("value", f"robot id {robot_id}")


@dataclass(frozen=True)
class RobotPose:
    """One robot in one camera frame: pool-frame position (m), heading (rad), velocity (m/s)."""

    robot_id: int
    x: float
    y: float
    heading: float
    vx: float = 0.0
    vy: float = 0.0
    measured: bool = True  # seen in this frame (False: predicted by the tracker)

    LAYOUT = struct.Struct("<BBfffff")


@dataclass(frozen=True)
class Tracks:
    """Every tracked robot's pose for one camera frame; `stamp` in s (pool computer clock)."""

    stamp: float
    frame: int
    robots: tuple[RobotPose, ...]

    KIND = Kind.TRACKS
    LAYOUT = struct.Struct("<dIB")

    def pack(self) -> bytes:
        if len(self.robots) > MAX_ROBOTS:
            raise SchemaError("value", "too many robots")
        out = [self.LAYOUT.pack(self.stamp, self.frame, len(self.robots))]
        out += [RobotPose.LAYOUT.pack(p.robot_id, p.measured, p.x, p.y, p.heading, p.vx, p.vy) for p in self.robots]
        return b"".join(out)

    @classmethod
    def unpack(cls, body: bytes) -> "Tracks":
        if len(body) < cls.LAYOUT.size:
            raise SchemaError("length", f"{len(body)} bytes")
        stamp, frame, n = cls.LAYOUT.unpack_from(body)
        if len(body) != cls.LAYOUT.size + n * RobotPose.LAYOUT.size:
            raise SchemaError("length", f"{len(body)} bytes for {n} robots")
        robots = []
        for off in range(cls.LAYOUT.size, len(body), RobotPose.LAYOUT.size):
            rid, measured, x, y, heading, vx, vy = RobotPose.LAYOUT.unpack_from(body, off)
            _robot(rid)
            _finite(x, y, heading, vx, vy)
            if measured > 1 or abs(heading) > math.pi + 1e-6:
                raise SchemaError("value", f"robot {rid}")
            robots.append(RobotPose(rid, x, y, heading, vx, vy, bool(measured)))
        _finite(stamp)
        return cls(stamp, frame, tuple(robots))


@dataclass(frozen=True)
class Command:
    """A CPG command for one robot: ω (Hz, ≥ 0), b (rad); `seq` counts the sender's commands."""

    stamp: float
    robot_id: int
    seq: int
    omega: float
    offset: float

    KIND = Kind.COMMAND
    LAYOUT = struct.Struct("<dBIff")

    def pack(self) -> bytes:
        return self.LAYOUT.pack(self.stamp, self.robot_id, self.seq, self.omega, self.offset)

    @classmethod
    def unpack(cls, body: bytes) -> "Command":
        msg = cls(*_fixed(cls.LAYOUT, body))
        _robot(msg.robot_id)
        _finite(msg.stamp, msg.omega, msg.offset)
        if msg.omega < 0:
            raise SchemaError("value", "negative omega")
        return msg


@dataclass(frozen=True)
class RobotTelemetry:
    """What a robot reports over RF: applied ω (Hz) and b (rad), last RF sequence number,
    failsafe state (comms.frame.Failsafe values), battery (V); `stamp` when the host received it (s)."""

    stamp: float
    robot_id: int
    omega: float
    offset: float
    last_seq: int
    failsafe: int
    battery: float

    KIND = Kind.TELEMETRY
    LAYOUT = struct.Struct("<dBffHBf")

    def pack(self) -> bytes:
        return self.LAYOUT.pack(self.stamp, self.robot_id, self.omega, self.offset, self.last_seq, self.failsafe,
                                self.battery)

    @classmethod
    def unpack(cls, body: bytes) -> "RobotTelemetry":
        msg = cls(*_fixed(cls.LAYOUT, body))
        _robot(msg.robot_id)
        _finite(msg.stamp, msg.omega, msg.offset, msg.battery)
        if msg.failsafe > 3:
            raise SchemaError("value", f"failsafe state {msg.failsafe}")
        return msg


@dataclass(frozen=True)
class Event:
    """A run event; robot_id −1 when it concerns no single robot; `text` UTF-8, ≤ 255 bytes.

    `source` is not on the wire: the bus fills it with the publishing node named by the key
    the event arrived on (events/<node>, which the secured bus lets only that node use);
    "" for an event handed over in-process."""

    stamp: float
    kind: EventKind
    robot_id: int = -1
    text: str = ""
    source: str = dataclasses.field(default="", compare=False)

    KIND = Kind.EVENT
    LAYOUT = struct.Struct("<dBbB")

    def pack(self) -> bytes:
        text = self.text.encode()
        if len(text) > 255:
            raise SchemaError("length", "event text over 255 bytes")
        return self.LAYOUT.pack(self.stamp, int(self.kind), self.robot_id, len(text)) + text

    @classmethod
    def unpack(cls, body: bytes) -> "Event":
        if len(body) < cls.LAYOUT.size:
            raise SchemaError("length", f"{len(body)} bytes")
        stamp, kind, robot_id, n = cls.LAYOUT.unpack_from(body)
        if len(body) != cls.LAYOUT.size + n:
            raise SchemaError("length", f"{len(body)} bytes")
        _finite(stamp)
        try:
            return cls(stamp, EventKind(kind), robot_id, body[cls.LAYOUT.size:].decode())
        except (ValueError, UnicodeDecodeError) as err:
            raise SchemaError("value", str(err)) from None


Message = Tracks | Command | RobotTelemetry | Event
MESSAGES = {m.KIND: m for m in (Tracks, Command, RobotTelemetry, Event)}


_JSON_TYPES = {"float": "number", "bool": "boolean", "str": "string", "int": "integer", "EventKind": "integer"}


def json_schema(cls: type) -> dict:
    """The JSON Schema of a message class (or RobotPose), from its fields."""
    props = {}
    for f in dataclasses.fields(cls):
        if f.name == "robots":
            props[f.name] = {"type": "array", "items": json_schema(RobotPose)}
        else:
            props[f.name] = {"type": _JSON_TYPES[str(f.type)]}
    return {"type": "object", "title": f"sharkswarm.{cls.__name__}", "properties": props}


def to_dict(msg) -> dict:
    """A message as plain JSON values, field by field (`json_schema` describes it)."""
    def plain(value):
        if dataclasses.is_dataclass(value):
            return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, tuple):
            return [plain(v) for v in value]
        return int(value) if isinstance(value, IntEnum) else value
    return plain(msg)


def from_dict(cls: type, data: dict) -> Message:
    """The message of class `cls` that `to_dict` gave `data`; KeyError, TypeError or ValueError if it is not one."""
    if cls is Tracks:
        return Tracks(data["stamp"], data["frame"], tuple(RobotPose(**p) for p in data["robots"]))
    if cls is Event:
        return Event(data["stamp"], EventKind(data["kind"]), data["robot_id"], data["text"])
    return cls(**data)


def _fixed(layout: struct.Struct, body: bytes) -> tuple:
    if len(body) != layout.size:
        raise SchemaError("length", f"{len(body)} bytes, expected {layout.size}")
    return layout.unpack(body)


def encode(msg: Message) -> bytes:
    """The payload bytes of `msg`."""
    return HEADER.pack(MAGIC, SCHEMA_VERSION, msg.KIND) + msg.pack()


def decode(payload: bytes, expected: type | None = None) -> Message:
    """Decode and validate a payload (of class `expected` if given); raises SchemaError."""
    payload = bytes(payload)
    if len(payload) < HEADER.size:
        raise SchemaError("length", f"{len(payload)} bytes")
    magic, version, kind = HEADER.unpack_from(payload)
    if magic != MAGIC:
        raise SchemaError("magic")
    if version != SCHEMA_VERSION:
        raise SchemaError("version", f"schema version {version}, expected {SCHEMA_VERSION}")
    cls = MESSAGES.get(kind)
    if cls is None or (expected is not None and cls is not expected):
        raise SchemaError("kind", f"kind {kind}")
    try:
        return cls.unpack(payload[HEADER.size:])
    except struct.error as err:  # pragma: no cover - lengths are checked first
        raise SchemaError("length", str(err)) from None


class Receiver:
    """Wraps a callback: decodes each payload, drops bad ones (counted by reason, logged once per source,
    passed to `on_dropped(error, source)` if set)."""

    def __init__(self, expected: type, callback: Callable[[Message], None]):
        self.expected, self.callback = expected, callback
        self.source_of: Callable[[str], str] | None = None  # key → publishing node, set into msg.source
        self.robot_of: Callable[[str], int | None] | None = None  # key → the robot it names: the payload's must match
        self.on_dropped: Callable[[SchemaError, str], None] | None = None
        self.dropped: Counter[str] = Counter()
        self._logged: set[str] = set()

    def __call__(self, payload: bytes, source: str) -> None:
        try:
            msg = decode(payload, self.expected)
            if self.robot_of is not None and msg.robot_id != (named := self.robot_of(source)):
                raise SchemaError("key", f"the payload names robot {msg.robot_id}, its key robot {named}")
        except SchemaError as err:
            self.dropped[err.reason] += 1
            if source not in self._logged:
                self._logged.add(source)
                log.warning("dropping bad %s payload from %s: %s (further drops from it are only counted)",
                            self.expected.__name__, source, err)
            if self.on_dropped is not None:
                self.on_dropped(err, source)
            return
        if self.source_of is not None:
            msg = dataclasses.replace(msg, source=self.source_of(source))
        self.callback(msg)

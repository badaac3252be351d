"""RF frame authentication (docs/rf-protocol.md, "Signing", "Freshness"): keys, timestamps, replay, freshness.

- `Keyring`: the pool's secrets, one 32-byte key per robot (both directions of its link) and
  one broadcast key, which robots accept for STOP only; saved as one key file per robot in
  the layout the firmware loads (`rf_keys_load` in comms/firmware/rf_frame.c).
- `TimestampSource`: a sender's 48-bit timestamps, strictly increasing, never repeated across
  a restart: a block of `reserve` values ahead is written to persistent storage before any is used.
- `ReplayWindow`: per (sender, link id) only timestamps above every one accepted before (RAM only).
- `SentLog`: the frames an endpoint sent lately, per peer, with the local time of each: a frame
  that echoes one was signed after it was sent.
- `FrameGuard`: the receiver's decision on decoded frames (addressee, sender, broadcast, MAC,
  window, freshness), rejections counted by reason; a robot's guard also tracks the host's clock.
"""

from __future__ import annotations

import json
import os
import secrets
import struct
import time
import zlib
from collections import Counter, deque
from pathlib import Path
from typing import Callable, MutableMapping

from . import frame as rf

AUTH_REASONS = ("sender", "broadcast", "mac", "replay", "stale", "unsynced", "late")  # checked by FrameGuard, in order
REJECT_REASONS = rf.CODEC_REASONS + AUTH_REASONS
MAVLINK_EPOCH = 1420070400.0  # 2015-01-01 00:00:00 UTC: the host's timestamps count 10 µs ticks from it
TICKS_PER_S = 100_000
HOST_RESERVE = 10 * TICKS_PER_S  # host: timestamps reserved per storage write (10 s)
ROBOT_RESERVE = 1 << 16  # robot: frames reserved per flash write
MAX_AGE = TICKS_PER_S // 2  # 0.5 s: how far behind the robot's estimate of the host clock a host frame may be;
#                             the host: how long ago the frame a telemetry echoes may have been sent
ECHO_WINDOW = TICKS_PER_S // 4  # 0.25 s: an echo proves a host frame fresh (and syncs the robot's estimate)
#                                 only for a telemetry the robot sent this recently
SENT_HISTORY = 16  # frames remembered per peer for the echoes of its answers
KEY_FILE = struct.Struct("<4sBB32s32s")  # magic, format version, robot id, robot key, broadcast key; + CRC-32
KEY_MAGIC = b"SKEY"
MAX_LINKS = 4  # link ids 0–3: a robot keeps one replay window and host clock estimate per host link


def ticks(seconds: float) -> int:
    """`seconds` in 10 µs ticks, the unit of timestamps and of the receivers' clocks."""
    return round(seconds * TICKS_PER_S)


class KeyFileError(ValueError):
    """A key file or key directory is missing, corrupt or inconsistent."""


class Keyring:
    """Per-robot RF keys and the broadcast key. Never printed: repr shows only the robot ids."""

    def __init__(self, robots: dict[int, bytes], broadcast: bytes):
        for robot_id, key in {**robots, "broadcast": broadcast}.items():
            if len(key) != rf.KEY_SIZE:
                raise KeyFileError(f"RF key of {robot_id}: {len(key)} bytes, need {rf.KEY_SIZE}")
        bad = [r for r in robots if not 0 <= r <= rf.MAX_ROBOT_ID]
        if bad:
            raise KeyFileError(f"robot ids must be in 0…{rf.MAX_ROBOT_ID}, got {bad}")
        self._robots, self._broadcast = dict(robots), bytes(broadcast)

    @classmethod
    def generate(cls, robot_ids) -> "Keyring":
        """Fresh random keys (secrets.token_bytes) for `robot_ids`."""
        return cls({int(r): secrets.token_bytes(rf.KEY_SIZE) for r in robot_ids}, secrets.token_bytes(rf.KEY_SIZE))

    @property
    def robot_ids(self) -> tuple[int, ...]:
        return tuple(sorted(self._robots))

    @property
    def broadcast(self) -> bytes:
        return self._broadcast

    def robot(self, robot_id: int) -> bytes | None:
        """Robot `robot_id`'s key, None if it has none."""
        return self._robots.get(robot_id)

    def only(self, robot_id: int) -> "Keyring":
        """What robot `robot_id`'s firmware holds: its own key and the broadcast key."""
        return Keyring({robot_id: self._robots[robot_id]}, self._broadcast)

    def __repr__(self) -> str:
        return f"Keyring(robots={list(self.robot_ids)}, keys hidden)"

    # ---- files ------------------------------------------------------------------------
    def key_file(self, robot_id: int) -> bytes:
        """Robot `robot_id`'s key file: KEY_FILE fields + CRC-32 LE (74 bytes; docs/rf-protocol.md)."""
        body = KEY_FILE.pack(KEY_MAGIC, 1, robot_id, self._robots[robot_id], self._broadcast)
        return body + struct.pack("<I", zlib.crc32(body))

    def save(self, folder: str | os.PathLike) -> list[Path]:
        """Write `robot-<id>.key` per robot into `folder` (mode 0700, files 0600); returns the paths."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True, mode=0o700)
        os.chmod(folder, 0o700)
        paths = []
        for robot_id in self.robot_ids:
            path = folder / f"robot-{robot_id}.key"
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "wb") as f:
                f.write(self.key_file(robot_id))
            os.chmod(path, 0o600)
            paths.append(path)
        return paths

    @classmethod
    def load(cls, folder: str | os.PathLike) -> "Keyring":
        """Read every `robot-<id>.key` in `folder`; they must share one broadcast key."""
        folder = Path(folder)
        files = sorted(folder.glob("robot-*.key"))
        if not files:
            raise KeyFileError(f"{folder}: no robot-<id>.key files (make them with `shark-runtime keys init`)")
        robots, broadcast = {}, set()
        for path in files:
            robot_id, key, bkey = parse_key_file(path.read_bytes(), path)
            robots[robot_id] = key
            broadcast.add(bkey)
        if len(broadcast) != 1:
            raise KeyFileError(f"{folder}: the key files hold different broadcast keys; re-run `shark-runtime keys init`")
        return cls(robots, broadcast.pop())


def parse_key_file(data: bytes, where: object = "key file") -> tuple[int, bytes, bytes]:
    """(robot id, robot key, broadcast key) of one key file; KeyFileError naming what is wrong."""
    if len(data) != KEY_FILE.size + 4:
        raise KeyFileError(f"{where}: {len(data)} bytes, a key file has {KEY_FILE.size + 4}")
    if struct.unpack_from("<I", data, KEY_FILE.size)[0] != zlib.crc32(data[:KEY_FILE.size]):
        raise KeyFileError(f"{where}: CRC mismatch (corrupt key file)")
    magic, version, robot_id, key, bkey = KEY_FILE.unpack_from(data)
    if magic != KEY_MAGIC or version != 1:
        raise KeyFileError(f"{where}: not a version-1 sharkswarm key file")
    return robot_id, key, bkey


# ---- persistent counters ----------------------------------------------------------------
class FileStore(dict):
    """A MutableMapping of named integers kept in a JSON file; every assignment is written (atomically)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        try:
            data = json.loads(self.path.read_text()) if self.path.exists() else {}
        except (OSError, ValueError) as err:
            raise KeyFileError(f"{self.path}: unreadable RF counter state ({err}); it guards against replays, "
                            "so fix or remove it only with new keys") from None
        super().__init__({str(k): int(v) for k, v in data.items()})

    def __setitem__(self, name: str, value: int) -> None:
        super().__setitem__(name, int(value))
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(json.dumps(dict(self)))
        os.replace(tmp, self.path)


class TimestampSource:
    """A sender's 48-bit timestamps: each above the last, and above every one issued before a restart.

    `wall` (host): 10 µs ticks since 2015-01-01 UTC, as MAVLink 2 does, but never below last + 1;
    None (robot, no clock): a plain counter. Before a value beyond `store[name]` is handed out,
    `store[name]` is advanced by `reserve` (one write per block), and a new source starts above it.
    """

    def __init__(self, store: MutableMapping[str, int] | None = None, name: str = "tx",
                 wall: Callable[[], float] | None = time.time, reserve: int = HOST_RESERVE):
        self.store = store if store is not None else {}
        self.name, self.wall, self.reserve = name, wall, reserve
        self.last = self.store.get(name, 0)

    @classmethod
    def for_robot(cls, flash: MutableMapping[str, int] | None = None) -> "TimestampSource":
        return cls(flash, "tx", None, ROBOT_RESERVE)

    def next(self) -> int:
        now = 0 if self.wall is None else int((self.wall() - MAVLINK_EPOCH) * TICKS_PER_S)
        t = max(now, self.last + 1)
        if t > rf.MAX_TIMESTAMP:
            raise OverflowError("48-bit RF timestamp exhausted: provision new keys")
        if t > self.store.get(self.name, 0):
            self.store[self.name] = min(t + self.reserve, rf.MAX_TIMESTAMP)
        self.last = t
        return t


class ReplayWindow:
    """Accepts per (sender, link id) only timestamps above every one accepted before.

    A rejected timestamp is "replay" if it is one of the last `history` accepted, else "stale".
    Kept in RAM: after a reboot or restart the echo rule (FrameGuard) proves frames fresh.
    """

    def __init__(self, history: int = 16):
        self.history = history
        self._last: dict[tuple[int, int], int] = {}
        self._recent: dict[tuple[int, int], deque] = {}

    def last(self, src: int, link_id: int) -> int:
        """The highest timestamp accepted from (src, link_id); 0 if none."""
        return self._last.get((src, link_id), 0)

    def check(self, src: int, link_id: int, timestamp: int) -> str | None:
        """None if `timestamp` is new for (src, link_id), else "replay" or "stale"."""
        stream = (src, link_id)
        if stream not in self._last or timestamp > self._last[stream]:
            return None
        return "replay" if timestamp in self._recent[stream] else "stale"

    def accept(self, src: int, link_id: int, timestamp: int) -> None:
        self._last[(src, link_id)] = timestamp
        self._recent.setdefault((src, link_id), deque(maxlen=self.history)).append(timestamp)


class SentLog:
    """The last `history` frames an endpoint sent to each peer, with the local time (ticks) of each."""

    def __init__(self, history: int = SENT_HISTORY):
        self.history = history
        self._sent: dict[int, deque] = {}

    def add(self, f: rf.Frame, now: int) -> None:
        self._sent.setdefault(f.dst, deque(maxlen=self.history)).append((f, now))

    def find(self, peer: int, timestamp: int) -> tuple[rf.Frame, int] | None:
        """(frame, local time sent) of the frame `timestamp` sent to `peer`; None if not one of those remembered."""
        return next(((f, at) for f, at in self._sent.get(peer, ()) if f.timestamp == timestamp), None)


class FrameGuard:
    """A receiver's checks on decoded frames, after the codec's (docs/rf-protocol.md, "Receiving").

    A robot (own_id ≤ MAX_ROBOT_ID) takes SET_CPG/STOP/HEARTBEAT from the host under its key, and
    broadcast STOP under the broadcast key, if fresh: echoing one of its telemetry frames sent at
    most ECHO_WINDOW ago (which sets its estimate of the host's clock on that link, `host_clock`),
    or at most MAX_AGE behind that estimate (which it raises to the frame's timestamp). The host
    takes TELEMETRY on its own link from robots in its keyring, if it echoes one of the host's
    frames sent at most MAX_AGE ago. `sent(frame, now)` records each frame the endpoint transmits.
    Times are the receiver's local clock in ticks. Frames addressed to someone else are not for
    this receiver: skipped, counted in `not_mine`.
    """

    ROBOT_ACCEPTS = (rf.MsgType.SET_CPG, rf.MsgType.STOP, rf.MsgType.HEARTBEAT)

    def __init__(self, own_id: int, keys: Keyring, host_id: int = rf.HOST_ID, link_id: int = 0):
        self.own_id, self.keys, self.host_id, self.link_id = own_id, keys, host_id, link_id
        self.is_robot = own_id <= rf.MAX_ROBOT_ID
        self.window = ReplayWindow()
        self.outbox = SentLog()
        self.offsets: dict[int, int] = {}  # robot: link id → host clock − robot clock (ticks), once synced
        self.rejected: Counter[str] = Counter()
        self.not_mine = 0

    def sent(self, f: rf.Frame, now: int) -> None:
        """Record a frame this endpoint transmitted at local time `now` (broadcasts get no answer)."""
        if f.dst != rf.BROADCAST_ID:
            self.outbox.add(f, now)

    def answered(self, f: rf.Frame) -> rf.Frame | None:
        """The frame this endpoint sent that `f` echoes, if it is one of those remembered."""
        found = self.outbox.find(f.src, f.echo)
        return None if found is None else found[0]

    def host_clock(self, link_id: int, now: int) -> int | None:
        """Robot: its estimate of the host's clock on `link_id` at local time `now`; None before a sync."""
        offset = self.offsets.get(link_id)
        return None if offset is None else now + offset

    def verdict(self, f: rf.Frame, now: int) -> str | None:
        """None if `f` is for this receiver, authentic, new and fresh at local time `now` (its timestamp is
        then consumed); else "not mine" or the rejection reason (counted)."""
        reason = self._reason(f, now)
        if reason is None:
            self._accept(f, now)
        elif reason == "not mine":
            self.not_mine += 1
        else:
            self.rejected[reason] += 1
        return reason

    def admit(self, f: rf.Frame, now: int) -> bool:
        """Whether `f` is accepted at local time `now` (verdict None)."""
        return self.verdict(f, now) is None

    def _reason(self, f: rf.Frame, now: int) -> str | None:
        broadcast = f.dst == rf.BROADCAST_ID
        if f.dst != self.own_id and not (broadcast and self.is_robot):
            return "not mine"
        if f.link_id >= MAX_LINKS:
            return "sender"
        if self.is_robot:
            if f.src != self.host_id or f.msg.TYPE not in self.ROBOT_ACCEPTS:
                return "sender"
            if broadcast and f.msg.TYPE != rf.MsgType.STOP:
                return "broadcast"
            key = self.keys.broadcast if broadcast else self.keys.robot(self.own_id)
        else:
            if f.link_id != self.link_id:
                return "not mine"  # another host radio's robot traffic
            key = self.keys.robot(f.src)
            if key is None or f.msg.TYPE != rf.MsgType.TELEMETRY:
                return "sender"
        if not rf.mac_matches(key, f):
            return "mac"
        return self.window.check(f.src, f.link_id, f.timestamp) or self._freshness(f, now)

    def _echoed_within(self, f: rf.Frame, now: int, limit: int) -> bool:
        found = self.outbox.find(f.src, f.echo)
        return found is not None and 0 <= now - found[1] <= limit

    def _freshness(self, f: rf.Frame, now: int) -> str | None:
        if not self.is_robot:
            return None if self._echoed_within(f, now, MAX_AGE) else "late"
        if self._echoed_within(f, now, ECHO_WINDOW):
            return None
        host = self.host_clock(f.link_id, now)
        if host is None:
            return "unsynced"
        return "late" if host - f.timestamp > MAX_AGE else None

    def _accept(self, f: rf.Frame, now: int) -> None:
        self.window.accept(f.src, f.link_id, f.timestamp)
        if self.is_robot:
            offset = f.timestamp - now
            if not self._echoed_within(f, now, ECHO_WINDOW):  # the age rule only ever raises the estimate
                offset = max(offset, self.offsets[f.link_id])
            self.offsets[f.link_id] = offset

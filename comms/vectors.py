"""Test vectors of the RF frame codec, shared by the Python and the C implementation.

`python -m sharkswarm.comms.vectors` regenerates comms/firmware/rf_vectors.json. Frames
are described by their wire integers (mHz, mrad, mV) so that both codecs compare exactly;
their MACs are computed here with Python's hmac/hashlib under the fixed test keys of
`vector_keyring()` (published in the file: test keys, never a pool's). `receiver` is a
sequence of steps fed in order to robot 0's receiver: at robot clock `at` (ticks), after it
sent the telemetry timestamps `sent`, one frame, what it must decide, and its estimate of the
host clock on links 0 and 1 afterwards (None: not synced).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import random
import zlib
from pathlib import Path

from . import frame as rf
from .signing import ECHO_WINDOW, MAX_AGE, FrameGuard, Keyring

VECTORS_PATH = Path(__file__).with_name("firmware") / "rf_vectors.json"
FIELDS = ("version", "dst", "src", "seq", "type", "omega_mhz", "offset_mrad", "last_seq", "failsafe", "battery_mv",
          "link_id", "timestamp", "echo")


def vector_keyring(n_robots: int = 8) -> Keyring:
    """Deterministic keys for the vectors: SHA-256 of "sharkswarm test key <id>" (and "… broadcast")."""
    key = lambda name: hashlib.sha256(f"sharkswarm test key {name}".encode()).digest()  # noqa: E731
    return Keyring({i: key(i) for i in range(n_robots)}, key("broadcast"))


def key_for(keys: Keyring, f: rf.Frame) -> bytes:
    """The key a frame is signed with: the broadcast key, else the robot's (dst or src)."""
    if f.dst == rf.BROADCAST_ID:
        return keys.broadcast
    return keys.robot(f.dst if f.dst <= rf.MAX_ROBOT_ID else f.src)


def frame_to_fields(f: rf.Frame) -> dict:
    """The wire integers of a frame (fields a message does not have are 0)."""
    d = dict.fromkeys(FIELDS, 0)
    d.update(version=f.version, dst=f.dst, src=f.src, seq=f.seq, type=int(f.msg.TYPE), link_id=f.link_id,
             timestamp=f.timestamp, echo=f.echo)
    if isinstance(f.msg, (rf.SetCpg, rf.Telemetry)):
        d.update(omega_mhz=round(f.msg.omega * rf.OMEGA_SCALE), offset_mrad=round(f.msg.offset * rf.OFFSET_SCALE))
    if isinstance(f.msg, rf.Telemetry):
        d.update(last_seq=f.msg.last_seq, failsafe=int(f.msg.failsafe), battery_mv=round(f.msg.battery * rf.BATTERY_SCALE))
    return d


def fields_to_frame(d: dict) -> rf.Frame:
    """Inverse of frame_to_fields."""
    t = rf.MsgType(d["type"])
    w, b = d["omega_mhz"] / rf.OMEGA_SCALE, d["offset_mrad"] / rf.OFFSET_SCALE
    msg = {rf.MsgType.SET_CPG: lambda: rf.SetCpg(w, b), rf.MsgType.STOP: rf.Stop, rf.MsgType.HEARTBEAT: rf.Heartbeat,
           rf.MsgType.TELEMETRY: lambda: rf.Telemetry(w, b, d["last_seq"], rf.Failsafe(d["failsafe"]),
                                                      d["battery_mv"] / rf.BATTERY_SCALE)}[t]()
    return rf.Frame(d["dst"], d["src"], d["seq"], msg, d["link_id"], d["timestamp"], d["echo"], version=d["version"])


def sealed(body: bytes) -> bytes:
    """Wire bytes for an arbitrary body with a correct CRC (to build bad frames the CRC passes)."""
    return rf.cobs_encode(body + rf.CRC.pack(zlib.crc32(body))) + b"\x00"


def _signature(link_id: int, timestamp: int, echo: int = 0, mac: bytes = bytes(rf.MAC_SIZE)) -> bytes:
    return bytes((link_id,)) + timestamp.to_bytes(rf.TIMESTAMP_SIZE, "little") + echo.to_bytes(
        rf.TIMESTAMP_SIZE, "little") + mac


def generate(seed: int = 6) -> dict:
    """All vectors: valid frames, rejected frames with their reason, and byte streams."""
    r = random.Random(seed)
    keys = vector_keyring()
    frames = [
        rf.Frame(0, rf.HOST_ID, 0, rf.SetCpg(0.0, 0.0), 0, 1),
        rf.Frame(3, rf.HOST_ID, 1, rf.SetCpg(1.5, -0.25), 0, 378_520_000_000, 65_537),
        rf.Frame(6, rf.HOST_ID, 0xFFFF, rf.SetCpg(65.535, 32.767), 3, rf.MAX_TIMESTAMP, rf.MAX_TIMESTAMP),
        rf.Frame(1, rf.HOST_ID, 256, rf.SetCpg(2.0, -32.767), 1, 0x0000_0100_0000, 0x0000_0001_0000),
        rf.Frame(rf.BROADCAST_ID, rf.HOST_ID, 42, rf.Stop(), 0, 0xFFFF_FFFF),
        rf.Frame(2, rf.HOST_ID, 0, rf.Heartbeat(), 0, 0, 1),
        rf.Frame(rf.HOST_ID, 4, 7, rf.Telemetry(0.8, 0.1, 6, rf.Failsafe.ACTIVE, 7.4), 0, (3 << 32) | 17,
                 378_520_000_000),
        rf.Frame(rf.HOST_ID, 0, 0, rf.Telemetry(0.0, 0.0, 0, rf.Failsafe.IDLE, 0.0), 0, 1 << 32),
        rf.Frame(rf.HOST_ID, 5, 9, rf.Telemetry(0.0, 0.0, 0xFFFF, rf.Failsafe.TRIPPED, 65.535), 2, 0x0102_0304_0506,
                 0x0605_0403_0201),
    ]
    for _ in range(12):
        kind = r.choice(list(rf.MESSAGES.values()))
        msg = {rf.SetCpg: lambda: rf.SetCpg(r.randint(0, 4000) / 1000, r.randint(-800, 800) / 1000),
               rf.Stop: rf.Stop, rf.Heartbeat: rf.Heartbeat,
               rf.Telemetry: lambda: rf.Telemetry(r.randint(0, 4000) / 1000, r.randint(-800, 800) / 1000,
                                                  r.randint(0, 0xFFFF), r.choice(list(rf.Failsafe)),
                                                  r.randint(6000, 8400) / 1000)}[kind]()
        dst, src = (rf.HOST_ID, r.randint(0, 6)) if kind is rf.Telemetry else (r.randint(0, 6), rf.HOST_ID)
        frames.append(rf.Frame(dst, src, r.randint(0, 0xFFFF), msg, r.randint(0, 3), r.randint(0, rf.MAX_TIMESTAMP),
                               r.randint(0, rf.MAX_TIMESTAMP)))
    signed = lambda f: rf.encode(f, key_for(keys, f))  # noqa: E731
    good = signed(frames[1])
    flipped = bytearray(good)
    flipped[4] ^= 0x10
    header, v = rf.HEADER.pack, rf.PROTOCOL_VERSION
    sig = _signature(0, 5)
    rejects = [
        ("crc_bit_flip", bytes(flipped), "crc"),
        ("unsigned_v1", sealed(header(1, 3, rf.HOST_ID, 1, rf.MsgType.SET_CPG) + b"\xdc\x05\x06\xff"), "unsigned"),
        ("wrong_version", sealed(header(4, 3, rf.HOST_ID, 1, rf.MsgType.SET_CPG) + b"\xdc\x05\x06\xff" + sig),
         "version"),
        ("retired_v2_no_echo", sealed(header(2, 3, rf.HOST_ID, 1, rf.MsgType.SET_CPG) + b"\xdc\x05\x06\xff"
                                      + sig[:1 + rf.TIMESTAMP_SIZE] + sig[-rf.MAC_SIZE:]), "version"),
        ("no_signature", sealed(header(v, 3, rf.HOST_ID, 1, rf.MsgType.SET_CPG) + b"\xdc\x05\x06\xff"), "length"),
        ("unknown_type", sealed(header(v, 3, rf.HOST_ID, 1, 0x7E) + sig), "type"),
        ("payload_too_short", sealed(header(v, 3, rf.HOST_ID, 1, rf.MsgType.SET_CPG) + b"\x01" + sig), "payload"),
        ("stop_with_payload", sealed(header(v, 3, rf.HOST_ID, 1, rf.MsgType.STOP) + b"\x01" + sig), "payload"),
        ("offset_int16_min", sealed(header(v, 3, rf.HOST_ID, 1, rf.MsgType.SET_CPG) + b"\x01\x00\x00\x80" + sig),
         "payload"),
        ("failsafe_out_of_range", sealed(header(v, rf.HOST_ID, 2, 1, rf.MsgType.TELEMETRY)
                                         + b"\x01\x00\x02\x00\x03\x00\x04\x05\x06" + sig), "payload"),
        ("too_short", sealed(b"\x01\x02"), "length"),
        ("too_long", sealed(header(v, 3, rf.HOST_ID, 1, rf.MsgType.SET_CPG) + bytes(range(1, 40))), "length"),
        ("cobs_code_past_end", b"\x09\x01\x02\x00", "cobs"),
        ("truncated", good[:-4] + b"\x00", "cobs"),
    ]
    for name, wire, why in rejects:
        if _reason(wire) != why:
            raise AssertionError(f"reject vector {name}: frame.py says {_reason(wire)}, expected {why}")
    streams = []
    for k in range(6):
        chunks, expect = [bytes(r.randrange(256) for _ in range(r.randint(0, 40)))], []
        for _ in range(r.randint(1, 5)):
            f = r.choice(frames)
            chunks += [b"\x00", signed(f), bytes(r.randrange(1, 256) for _ in range(r.randint(0, 50)))]
            expect.append(f)
        chunks.append(b"\x00")
        data = b"".join(chunks)
        dec = rf.StreamDecoder()
        got = [dataclasses.replace(g, mac=b"") for g in dec.feed(data)]
        if got != expect:
            raise AssertionError(f"stream {k}: garbage formed a valid frame; change the seed")
        streams.append({"name": f"garbage_{k}", "bytes": data.hex(), "frames": [frame_to_fields(f) for f in expect],
                        "rejected": sum(dec.rejected.values())})
    return {
        "protocol_version": rf.PROTOCOL_VERSION,
        "keys": {**{str(i): keys.robot(i).hex() for i in keys.robot_ids}, "broadcast": keys.broadcast.hex()},
        "key_file_robot_3": keys.key_file(3).hex(),
        "frames": [{"fields": frame_to_fields(f), "mac": rf.frame_mac(key_for(keys, f), f).hex(), "wire": signed(f).hex()}
                   for f in frames],
        "rejects": [{"name": n, "wire": w.hex(), "reason": why} for n, w, why in rejects],
        "streams": streams,
        "receiver": receiver_sequence(keys),
    }


BOOTED = 1_000_000  # robot clock (ticks) of the receiver sequence's first step: 10 s after boot
HOST = 10**11  # host clock then (ticks since 2015-01-01)
GO = rf.SetCpg(1.0, 0.1)  # the receiver sequence's command


def receiver_sequence(keys: Keyring) -> list[dict]:
    """Steps fed in order to robot 0's receiver: its verdict on each frame ("ok", "not mine" or a reason)
    and its host clock estimates on links 0 and 1 afterwards (docs/rf-protocol.md, "Freshness")."""
    other = Keyring({0: hashlib.sha256(b"not the pool's key").digest()}, hashlib.sha256(b"nor this").digest())
    own, h, t, H = keys.robot(0), rf.HOST_ID, BOOTED, HOST

    def cmd(ts, echo=0, dst=0, src=h, msg=GO, link=0, key=own):
        return rf.encode(rf.Frame(dst, src, ts & 0xFFFF, msg, link, ts, echo), key)
    synced = cmd(H + 10_000, echo=7)
    stop = cmd(H + 20_000, msg=rf.Stop())
    late_at = t + 200_000
    steps = [  # (name, robot clock, telemetry sent then, wire, verdict)
        ("unsynced_after_boot", t, [], cmd(H), "unsynced"),
        ("unsynced_broadcast_stop", t, [7], cmd(H + 1, dst=rf.BROADCAST_ID, msg=rf.Stop(), key=keys.broadcast),
         "unsynced"),
        ("echo_of_a_recent_telemetry_syncs", t + 10_000, [], synced, "ok"),
        ("replayed", t + 10_000, [], synced, "replay"),
        ("newer_by_the_clock", t + 20_000, [], stop, "ok"),
        ("older_unseen", t + 20_000, [], cmd(H + 15_000), "stale"),
        ("other_robot", t + 20_000, [], cmd(H + 20_100, dst=1, key=keys.robot(1)), "not mine"),
        ("wrong_key", t + 20_000, [], cmd(H + 20_200, key=other.robot(0)), "mac"),
        ("forged_sender", t + 20_000, [], cmd(H + 20_300, src=0x77), "sender"),
        ("robot_as_sender", t + 20_000, [], cmd(H + 20_301, src=3), "sender"),
        ("telemetry_to_robot", t + 20_000, [], cmd(H + 20_302, msg=rf.Telemetry(0, 0, 0, rf.Failsafe.IDLE, 7.4)),
         "sender"),
        ("link_out_of_range", t + 20_000, [], cmd(H + 20_303, link=4), "sender"),
        ("broadcast_set_cpg", t + 20_000, [], cmd(H + 20_400, dst=rf.BROADCAST_ID, key=keys.broadcast), "broadcast"),
        ("broadcast_stop_own_key", t + 20_000, [], cmd(H + 20_500, dst=rf.BROADCAST_ID, msg=rf.Stop()), "mac"),
        ("broadcast_stop", t + 30_000, [], cmd(H + 30_000, dst=rf.BROADCAST_ID, msg=rf.Stop(), key=keys.broadcast),
         "ok"),
        ("unsigned_v1", t + 30_000, [], sealed(rf.HEADER.pack(1, 0, h, 7, rf.MsgType.SET_CPG) + b"\xe8\x03\x64\x00"),
         "unsigned"),
        ("other_link_unsynced", t + 30_000, [8], cmd(5, link=1), "unsynced"),
        ("other_link_echo_syncs", t + 40_000, [], cmd(6, echo=8, link=1), "ok"),
        ("older_than_max_age_late", late_at, [], cmd(H + late_at - t - MAX_AGE - 1), "late"),
        ("exactly_max_age", late_at, [9], cmd(H + late_at - t - MAX_AGE), "ok"),
        ("echo_past_its_window_late", late_at + ECHO_WINDOW + 1, [], cmd(H + 160_000, echo=9), "late"),
        ("echo_resyncs_a_clock_ahead", late_at + 40_000, [10], cmd(H + 170_000, echo=10), "ok"),
        ("echo_at_the_window_edge", late_at + 40_000 + ECHO_WINDOW, [11], cmd(7, echo=10, link=2), "ok"),
        ("echo_past_the_window_unsynced", late_at + 40_000 + ECHO_WINDOW + 1, [], cmd(8, echo=10, link=3),
         "unsynced"),
        ("ahead_of_the_estimate_raises_it", late_at + 70_000, [], cmd(H + 1_000_000, msg=rf.Heartbeat()), "ok"),
        ("replay_of_stop", late_at + 70_000, [], stop, "replay"),
        ("mac_bit_flipped_crc_fixed", late_at + 70_000, [], _flip_mac(cmd(H + 1_000_010)), "mac"),
    ]
    guard, decoder, out = FrameGuard(0, keys.only(0)), rf.StreamDecoder(), []
    for name, at, sent, data, expect in steps:
        for ts in sent:
            guard.sent(rf.Frame(h, 0, 0, rf.Telemetry(0, 0, 0, rf.Failsafe.IDLE, 7.4), 0, ts), at)
        got = _verdict(guard, decoder, data, at)
        if got != expect:
            raise AssertionError(f"receiver vector {name}: FrameGuard says {got}, expected {expect}")
        out.append({"name": name, "at": at, "sent": sent, "wire": data.hex(), "verdict": expect,
                    "host_clock": [guard.host_clock(link, at) for link in (0, 1)]})
    return out


def _flip_mac(wire: bytes) -> bytes:
    raw = bytearray(rf.cobs_decode(wire[:-1]))
    raw[-rf.CRC.size - 1] ^= 0x01
    return sealed(bytes(raw[:-rf.CRC.size]))


def _verdict(guard: FrameGuard, decoder: rf.StreamDecoder, data: bytes, now: int) -> str:
    before_rejected, before_mine = dict(decoder.rejected + guard.rejected), guard.not_mine
    if [f for f in decoder.feed(data) if guard.admit(f, now)]:
        return "ok"
    if guard.not_mine > before_mine:
        return "not mine"
    after = decoder.rejected + guard.rejected
    return next(r for r in after if after[r] > before_rejected.get(r, 0))


def _reason(wire: bytes) -> str:
    try:
        rf.decode(wire)
    except rf.FrameError as err:
        return err.reason
    raise AssertionError("expected a rejected frame")


def main() -> None:
    VECTORS_PATH.write_text(json.dumps(generate(), indent=1) + "\n")
    print(f"wrote {VECTORS_PATH}")  # noqa: T201 - the module's command line


if __name__ == "__main__":
    main()

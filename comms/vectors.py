"""Test vectors of the RF frame codec, shared by the Python and the C implementation.

`python -m sharkswarm.comms.vectors` regenerates comms/firmware/rf_vectors.json. Frames
are described by their wire integers (mHz, mrad, mV) so that both codecs compare exactly;
their MACs are computed here with Python's hmac/hashlib under the fixed test keys of
`vector_keyring()` (published in the file: test keys, never a pool's). `receiver` is a
sequence of frames fed in order to robot 0's receiver, with what it must decide.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import random
import zlib
from pathlib import Path

from . import frame as rf
from .signing import FrameGuard, Keyring

VECTORS_PATH = Path(__file__).with_name("firmware") / "rf_vectors.json"
FIELDS = ("version", "dst", "src", "seq", "type", "omega_mhz", "offset_mrad", "last_seq", "failsafe", "battery_mv",
          "link_id", "timestamp")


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
             timestamp=f.timestamp)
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
    return rf.Frame(d["dst"], d["src"], d["seq"], msg, d["link_id"], d["timestamp"], version=d["version"])


def sealed(body: bytes) -> bytes:
    """Wire bytes for an arbitrary body with a correct CRC (to build bad frames the CRC passes)."""
    return rf.cobs_encode(body + rf.CRC.pack(zlib.crc32(body))) + b"\x00"


def _signature(link_id: int, timestamp: int, mac: bytes = bytes(rf.MAC_SIZE)) -> bytes:
    return bytes((link_id,)) + timestamp.to_bytes(rf.TIMESTAMP_SIZE, "little") + mac


def generate(seed: int = 6) -> dict:
    """All vectors: valid frames, rejected frames with their reason, and byte streams."""
    r = random.Random(seed)
    keys = vector_keyring()
    frames = [
        rf.Frame(0, rf.HOST_ID, 0, rf.SetCpg(0.0, 0.0), 0, 1),
        rf.Frame(3, rf.HOST_ID, 1, rf.SetCpg(1.5, -0.25), 0, 378_520_000_000),
        rf.Frame(6, rf.HOST_ID, 0xFFFF, rf.SetCpg(65.535, 32.767), 3, rf.MAX_TIMESTAMP),
        rf.Frame(1, rf.HOST_ID, 256, rf.SetCpg(2.0, -32.767), 1, 0x0000_0100_0000),
        rf.Frame(rf.BROADCAST_ID, rf.HOST_ID, 42, rf.Stop(), 0, 0xFFFF_FFFF),
        rf.Frame(2, rf.HOST_ID, 0, rf.Heartbeat(), 0, 0),
        rf.Frame(rf.HOST_ID, 4, 7, rf.Telemetry(0.8, 0.1, 6, rf.Failsafe.ACTIVE, 7.4), 0, (3 << 32) | 17),
        rf.Frame(rf.HOST_ID, 0, 0, rf.Telemetry(0.0, 0.0, 0, rf.Failsafe.IDLE, 0.0), 0, 1 << 32),
        rf.Frame(rf.HOST_ID, 5, 9, rf.Telemetry(0.0, 0.0, 0xFFFF, rf.Failsafe.TRIPPED, 65.535), 0, 0x0102_0304_0506),
    ]
    for _ in range(12):
        kind = r.choice(list(rf.MESSAGES.values()))
        msg = {rf.SetCpg: lambda: rf.SetCpg(r.randint(0, 4000) / 1000, r.randint(-800, 800) / 1000),
               rf.Stop: rf.Stop, rf.Heartbeat: rf.Heartbeat,
               rf.Telemetry: lambda: rf.Telemetry(r.randint(0, 4000) / 1000, r.randint(-800, 800) / 1000,
                                                  r.randint(0, 0xFFFF), r.choice(list(rf.Failsafe)),
                                                  r.randint(6000, 8400) / 1000)}[kind]()
        dst, src = (rf.HOST_ID, r.randint(0, 6)) if kind is rf.Telemetry else (r.randint(0, 6), rf.HOST_ID)
        frames.append(rf.Frame(dst, src, r.randint(0, 0xFFFF), msg, r.randint(0, 3), r.randint(0, rf.MAX_TIMESTAMP)))
    signed = lambda f: rf.encode(f, key_for(keys, f))  # noqa: E731
    good = signed(frames[1])
    flipped = bytearray(good)
    flipped[4] ^= 0x10
    header, v = rf.HEADER.pack, rf.PROTOCOL_VERSION
    sig = _signature(0, 5)
    rejects = [
        ("crc_bit_flip", bytes(flipped), "crc"),
        ("unsigned_v1", sealed(header(1, 3, rf.HOST_ID, 1, rf.MsgType.SET_CPG) + b"\xdc\x05\x06\xff"), "unsigned"),
        ("wrong_version", sealed(header(3, 3, rf.HOST_ID, 1, rf.MsgType.SET_CPG) + b"\xdc\x05\x06\xff" + sig),
         "version"),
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


def receiver_sequence(keys: Keyring) -> list[dict]:
    """Frames fed in order to robot 0's receiver and its verdict on each: "ok", "not mine" or a reason."""
    other = Keyring({0: hashlib.sha256(b"not the pool's key").digest()}, hashlib.sha256(b"nor this").digest())
    own, h = keys.robot(0), rf.HOST_ID
    cmd = lambda ts, **kw: rf.Frame(kw.pop("dst", 0), kw.pop("src", h), ts & 0xFFFF,  # noqa: E731
                                    kw.pop("msg", rf.SetCpg(1.0, 0.1)), kw.pop("link", 0), ts)
    first = rf.encode(cmd(1000), own)
    steps = [
        ("first", first, "ok"),
        ("replayed", first, "replay"),
        ("newer", rf.encode(cmd(1010, msg=rf.Stop()), own), "ok"),
        ("older_unseen", rf.encode(cmd(1005), own), "stale"),
        ("other_robot", rf.encode(cmd(1020, dst=1), keys.robot(1)), "not mine"),
        ("wrong_key", rf.encode(cmd(1030), other.robot(0)), "mac"),
        ("forged_sender", rf.encode(cmd(1040, src=0x77), own), "sender"),
        ("robot_as_sender", rf.encode(cmd(1041, src=3), own), "sender"),
        ("telemetry_to_robot", rf.encode(rf.Frame(0, h, 1, rf.Telemetry(0, 0, 0, rf.Failsafe.IDLE, 7.4), 0, 1042),
                                         own), "sender"),
        ("link_out_of_range", rf.encode(cmd(1043, link=4), own), "sender"),
        ("broadcast_set_cpg", rf.encode(cmd(1050, dst=rf.BROADCAST_ID), keys.broadcast), "broadcast"),
        ("broadcast_stop_own_key", rf.encode(cmd(1060, dst=rf.BROADCAST_ID, msg=rf.Stop()), own), "mac"),
        ("broadcast_stop", rf.encode(cmd(1070, dst=rf.BROADCAST_ID, msg=rf.Stop()), keys.broadcast), "ok"),
        ("unsigned_v1", sealed(rf.HEADER.pack(1, 0, h, 7, rf.MsgType.SET_CPG) + b"\xe8\x03\x64\x00"), "unsigned"),
        ("other_link_starts_fresh", rf.encode(cmd(5, link=1), own), "ok"),
        ("heartbeat", rf.encode(cmd(1080, msg=rf.Heartbeat()), own), "ok"),
        ("replay_of_stop", rf.encode(cmd(1010, msg=rf.Stop()), own), "replay"),
        ("mac_bit_flipped_crc_fixed", _flip_mac(rf.encode(cmd(1090), own)), "mac"),
    ]
    guard, decoder, out = FrameGuard(0, keys.only(0)), rf.StreamDecoder(), []
    for name, data, expect in steps:
        got = _verdict(guard, decoder, data)
        if got != expect:
            raise AssertionError(f"receiver vector {name}: FrameGuard says {got}, expected {expect}")
        out.append({"name": name, "wire": data.hex(), "verdict": expect})
    return out


def _flip_mac(wire: bytes) -> bytes:
    raw = bytearray(rf.cobs_decode(wire[:-1]))
    raw[-rf.CRC.size - 1] ^= 0x01
    return sealed(bytes(raw[:-rf.CRC.size]))


def _verdict(guard: FrameGuard, decoder: rf.StreamDecoder, data: bytes) -> str:
    before_rejected, before_mine = dict(decoder.rejected + guard.rejected), guard.not_mine
    if [f for f in decoder.feed(data) if guard.admit(f)]:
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

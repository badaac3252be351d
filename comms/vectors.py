"""Test vectors of the RF frame codec, shared by the Python and the C implementation.

`python -m sharkswarm.comms.vectors` regenerates comms/firmware/rf_vectors.json. Frames
are described by their wire integers (mHz, mrad, mV) so that both codecs compare exactly.
"""

from __future__ import annotations

import json
import random
import zlib
from pathlib import Path

from . import frame as rf

VECTORS_PATH = Path(__file__).with_name("firmware") / "rf_vectors.json"
FIELDS = ("version", "dst", "src", "seq", "type", "omega_mhz", "offset_mrad", "last_seq", "failsafe", "battery_mv")


def frame_to_fields(f: rf.Frame) -> dict:
    """The wire integers of a frame (fields a message does not have are 0)."""
    d = dict.fromkeys(FIELDS, 0)
    d.update(version=f.version, dst=f.dst, src=f.src, seq=f.seq, type=int(f.msg.TYPE))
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
    return rf.Frame(d["dst"], d["src"], d["seq"], msg, d["version"])


def _sealed(body: bytes) -> bytes:
    """Wire bytes for an arbitrary body with a correct CRC (to build semantically bad frames)."""
    return rf.cobs_encode(body + rf.CRC.pack(zlib.crc32(body))) + b"\x00"


def generate(seed: int = 6) -> dict:
    """All vectors: valid frames, rejected frames with their reason, and byte streams."""
    r = random.Random(seed)
    frames = [
        rf.Frame(0, rf.HOST_ID, 0, rf.SetCpg(0.0, 0.0)),
        rf.Frame(3, rf.HOST_ID, 1, rf.SetCpg(1.5, -0.25)),
        rf.Frame(6, rf.HOST_ID, 0xFFFF, rf.SetCpg(65.535, 32.767)),
        rf.Frame(1, rf.HOST_ID, 256, rf.SetCpg(2.0, -32.767)),
        rf.Frame(rf.BROADCAST_ID, rf.HOST_ID, 42, rf.Stop()),
        rf.Frame(2, rf.HOST_ID, 0, rf.Heartbeat()),
        rf.Frame(rf.HOST_ID, 4, 7, rf.Telemetry(0.8, 0.1, 6, rf.Failsafe.ACTIVE, 7.4)),
        rf.Frame(rf.HOST_ID, 0, 0, rf.Telemetry(0.0, 0.0, 0, rf.Failsafe.IDLE, 0.0)),
        rf.Frame(rf.HOST_ID, 5, 9, rf.Telemetry(0.0, 0.0, 0xFFFF, rf.Failsafe.TRIPPED, 65.535)),
    ]
    for _ in range(12):
        kind = r.choice(list(rf.MESSAGES.values()))
        msg = {rf.SetCpg: lambda: rf.SetCpg(r.randint(0, 4000) / 1000, r.randint(-800, 800) / 1000),
               rf.Stop: rf.Stop, rf.Heartbeat: rf.Heartbeat,
               rf.Telemetry: lambda: rf.Telemetry(r.randint(0, 4000) / 1000, r.randint(-800, 800) / 1000,
                                                  r.randint(0, 0xFFFF), r.choice(list(rf.Failsafe)),
                                                  r.randint(6000, 8400) / 1000)}[kind]()
        dst, src = (rf.HOST_ID, r.randint(0, 6)) if kind is rf.Telemetry else (r.randint(0, 6), rf.HOST_ID)
        frames.append(rf.Frame(dst, src, r.randint(0, 0xFFFF), msg))
    good = rf.encode(frames[1])
    flipped = bytearray(good)
    flipped[4] ^= 0x10
    header = rf.HEADER.pack
    rejects = [
        ("crc_bit_flip", bytes(flipped), "crc"),
        ("wrong_version", _sealed(header(2, 3, rf.HOST_ID, 1, rf.MsgType.SET_CPG) + b"\xdc\x05\x06\xff"), "version"),
        ("unknown_type", _sealed(header(1, 3, rf.HOST_ID, 1, 0x7E)), "type"),
        ("payload_too_short", _sealed(header(1, 3, rf.HOST_ID, 1, rf.MsgType.SET_CPG) + b"\x01"), "payload"),
        ("stop_with_payload", _sealed(header(1, 3, rf.HOST_ID, 1, rf.MsgType.STOP) + b"\x01"), "payload"),
        ("offset_int16_min", _sealed(header(1, 3, rf.HOST_ID, 1, rf.MsgType.SET_CPG) + b"\x01\x00\x00\x80"), "payload"),
        ("failsafe_out_of_range", _sealed(header(1, rf.HOST_ID, 2, 1, rf.MsgType.TELEMETRY)
                                          + b"\x01\x00\x02\x00\x03\x00\x04\x05\x06"), "payload"),
        ("too_short", _sealed(b"\x01\x02"), "length"),
        ("too_long", _sealed(header(1, 3, rf.HOST_ID, 1, rf.MsgType.SET_CPG) + bytes(range(1, 24))), "length"),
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
            chunks += [b"\x00", rf.encode(f), bytes(r.randrange(1, 256) for _ in range(r.randint(0, 50)))]
            expect.append(f)
        chunks.append(b"\x00")
        data = b"".join(chunks)
        dec = rf.StreamDecoder()
        got = dec.feed(data)
        if got != expect:
            raise AssertionError(f"stream {k}: garbage formed a valid frame; change the seed")
        streams.append({"name": f"garbage_{k}", "bytes": data.hex(), "frames": [frame_to_fields(f) for f in expect],
                        "rejected": sum(dec.rejected.values())})
    return {
        "protocol_version": rf.PROTOCOL_VERSION,
        "frames": [{"fields": frame_to_fields(f), "wire": rf.encode(f).hex()} for f in frames],
        "rejects": [{"name": n, "wire": w.hex(), "reason": why} for n, w, why in rejects],
        "streams": streams,
    }


def _reason(wire: bytes) -> str:
    try:
        rf.decode(wire)
    except rf.FrameError as err:
        return err.reason
    raise AssertionError("expected a rejected frame")


def main() -> None:
    VECTORS_PATH.write_text(json.dumps(generate(), indent=1) + "\n")
    print(f"wrote {VECTORS_PATH}")


if __name__ == "__main__":
    main()

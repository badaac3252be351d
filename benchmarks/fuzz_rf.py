"""Mutation fuzzing of signed RF frames: does anything but the genuine frame get past the MAC?

Each trial signs a random valid frame for robot 0 (under the shared vector keys), mutates its
raw bytes (bit flips, byte changes, insertions, deletions, truncation, field-aware edits of
the header, timestamp, echo and MAC), **recomputes the CRC** so the corruption is not caught by
it, and hands the COBS-framed result to a fresh robot-0 receiver (decoder + FrameGuard) that has
sent one telemetry, which every frame echoes (so that, unchanged, it is fresh). A false accept
is a mutated frame (raw bytes differ from the original) that the receiver admits.
The C codec can judge the same frames (`--c`), through the vector harness.

    python benchmarks/fuzz_rf.py --frames 100000 [--seed 0] [--c]
    python benchmarks/fuzz_rf.py --libfuzzer 60    # tests/comms/rf_libfuzzer.c, clang ASan+UBSan, 60 s
"""

from __future__ import annotations

import argparse
import random
import subprocess
import tempfile
import time
import zlib
from collections import Counter
from pathlib import Path

from sharkswarm.comms import frame as rf
from sharkswarm.comms.signing import FrameGuard
from sharkswarm.comms.vectors import VECTORS_PATH, key_for, sealed, vector_keyring

KEYS = vector_keyring()
CHALLENGE = 1  # the timestamp of the telemetry the fuzzed receiver sent at boot (clock 0), echoed by every frame
OPS = (0, 0, 0, 1, 1, 1, 5, 5, 5, 6, 6, 6, 2, 3, 4)  # op codes of mutate(), weighted


def random_frame(r: random.Random) -> rf.Frame:
    """A valid frame robot 0 would act on (unicast SET_CPG/STOP/HEARTBEAT or broadcast STOP)."""
    kind = r.randrange(4)
    msg = (rf.SetCpg(r.randint(0, 4000) / 1000, r.randint(-800, 800) / 1000), rf.Stop(), rf.Heartbeat(),
           rf.Stop())[kind]
    dst = rf.BROADCAST_ID if kind == 3 else 0
    return rf.Frame(dst, rf.HOST_ID, r.randrange(1 << 16), msg, r.randrange(4), r.randrange(1, rf.MAX_TIMESTAMP),
                    CHALLENGE)


def mutate(raw: bytes, r: random.Random) -> bytes:
    """One to four random edits of the frame's body (header + payload + signature); CRC recomputed.

    In-place edits (which keep the layout, so only the MAC can tell) are drawn 3× as often as
    insertions, deletions and truncations (which the length and payload checks mostly catch)."""
    body = bytearray(raw[:-rf.CRC.size])
    for _ in range(r.randint(1, 4)):
        op = r.choice(OPS)
        i = r.randrange(len(body)) if body else 0
        if op == 0 and body:  # flip one bit
            body[i] ^= 1 << r.randrange(8)
        elif op == 1 and body:  # replace a byte
            body[i] = r.randrange(256)
        elif op == 2:  # insert a byte
            body.insert(i, r.randrange(256))
        elif op == 3 and body:  # delete a byte
            del body[i]
        elif op == 4:  # truncate
            del body[r.randrange(len(body) + 1):]
        elif op == 5 and len(body) > 5:  # re-address: another dst/src/type, the rest kept
            body[r.choice((1, 2, 5))] = r.choice((0, 1, rf.HOST_ID, rf.BROADCAST_ID, 0x77, 0x01, 0x02, 0x03, 0x81))
        elif op == 6 and len(body) >= rf.SIGNATURE_SIZE - 1:  # edit the timestamp, the echo or the MAC
            j = len(body) - r.randrange(1, rf.SIGNATURE_SIZE)
            body[j] = r.randrange(256)
    return bytes(body) + rf.CRC.pack(zlib.crc32(bytes(body)))


def trials(n: int, seed: int = 0):
    """(original wire, mutated wire, mutated raw differs) for n trials."""
    r = random.Random(seed)
    for _ in range(n):
        f = random_frame(r)
        wire = rf.encode(f, key_for(KEYS, f))
        raw = rf.cobs_decode(wire[:-1])
        bad = mutate(raw, r)
        yield wire, sealed(bad[:-rf.CRC.size]), bad != raw


def fuzz_receiver() -> FrameGuard:
    """A fresh robot-0 receiver at clock 0 that has just sent the telemetry CHALLENGE."""
    guard = FrameGuard(0, KEYS.only(0))
    guard.sent(rf.Frame(rf.HOST_ID, 0, 0, rf.Telemetry(0, 0, 0, rf.Failsafe.IDLE, 7.4), 0, CHALLENGE), 0)
    return guard


def python_verdict(wire: bytes) -> str:
    """What a fresh robot-0 receiver does with `wire`: "ok", "not mine" or the reject reason."""
    guard, decoder = fuzz_receiver(), rf.StreamDecoder()
    frames = decoder.feed(wire)
    if any(guard.admit(f, 0) for f in frames):
        return "ok"
    if guard.not_mine:
        return "not mine"
    return next(iter(decoder.rejected + guard.rejected), "empty")


def run(n: int, seed: int = 0, c_verdicts=None) -> dict:
    """Fuzz n frames; returns counts by verdict, false accepts and (with c_verdicts) C disagreements."""
    cases = list(trials(n, seed))
    t0 = time.perf_counter()
    verdicts = [python_verdict(bad) for _, bad, _ in cases]
    elapsed = time.perf_counter() - t0
    false_accepts = sum(v == "ok" and changed for v, (_, _, changed) in zip(verdicts, cases))
    decodable = [f for _, bad, changed in cases if changed for f in _decoded(bad)]
    report = {"frames": n, "seed": seed, "unchanged": sum(not c for _, _, c in cases),
              "verdicts": dict(Counter(verdicts).most_common()), "false_accepts": false_accepts,
              # every changed frame that still decodes, checked against the MAC alone (whatever else rejects it)
              "decodable_changed": len(decodable),
              "mac_valid_changed": sum(rf.mac_matches(key_for(KEYS, f) or KEYS.robot(0), f) for f in decodable),
              "python_s": round(elapsed, 2)}
    if c_verdicts is not None:
        c = c_verdicts([bad for _, bad, _ in cases])
        report["c_disagreements"] = sum(a != b for a, b in zip(verdicts, c))
        report["c_false_accepts"] = sum(v == "ok" and changed for v, (_, _, changed) in zip(c, cases))
    return report


def _decoded(wire: bytes) -> list[rf.Frame]:
    try:
        return [rf.decode(wire)]
    except rf.FrameError:
        return []


C_STATUS = {0: "ok", 1: "cobs", 2: "length", 3: "crc", 4: "version", 5: "type", 6: "payload", 7: "unsigned",
            8: "sender", 9: "broadcast", 10: "mac", 11: "replay", 12: "stale", 13: "not mine", 16: "unsynced",
            17: "late"}


def c_judge(harness: Path):
    """A c_verdicts function running the compiled vector harness (a fresh receiver per frame)."""
    key_file = KEYS.key_file(0).hex()

    def judge(wires: list[bytes]) -> list[str]:
        lines = [cmd for w in wires for cmd in (f"V 0 {key_file}", f"C {CHALLENGE}", f"W {w.hex()}")]
        out = subprocess.run([str(harness)], input="\n".join(lines) + "\n", capture_output=True, text=True,
                             check=True, timeout=600).stdout.splitlines()
        verdicts, current = [], None
        for line in out:
            if line == "OK":
                current = "empty"
            elif line == "END":
                verdicts.append(current)
            elif line.startswith("R "):
                current = C_STATUS[int(line[2:])]
            else:
                current = C_STATUS[int(line)]
        return verdicts
    return judge


FIRMWARE = VECTORS_PATH.parent
TESTS = Path(__file__).resolve().parents[1] / "tests" / "comms"  # the C harnesses of the source checkout
CODEC = [str(FIRMWARE / "rf_frame.c"), str(FIRMWARE / "rf_sha256.c")]


def build_harness(out_dir: Path) -> Path:
    exe = out_dir / "rf_harness"
    subprocess.run(["gcc", "-std=c99", "-O2", f"-I{FIRMWARE}", *CODEC, str(TESTS / "rf_vector_harness.c"),
                    "-o", str(exe)], check=True)
    return exe


def libfuzzer(seconds: int, out_dir: Path) -> int:
    """Build tests/comms/rf_libfuzzer.c with clang (libFuzzer, ASan, UBSan) and run it; its exit status."""
    exe = out_dir / "rf_libfuzzer"
    subprocess.run(["clang", "-g", "-O1", "-fsanitize=fuzzer,address,undefined", "-fno-sanitize-recover=all",
                    f"-I{FIRMWARE}", *CODEC, str(TESTS / "rf_libfuzzer.c"), "-o", str(exe)], check=True)
    return subprocess.run([str(exe), f"-max_total_time={seconds}", "-print_final_stats=1"]).returncode


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--c", action="store_true", help="also judge every frame with the C codec (needs gcc)")
    parser.add_argument("--libfuzzer", type=int, metavar="SECONDS", help="run the libFuzzer harness instead")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if args.libfuzzer:
            raise SystemExit(libfuzzer(args.libfuzzer, Path(tmp)))
        judge = c_judge(build_harness(Path(tmp))) if args.c else None
        print(run(args.frames, args.seed, judge))


if __name__ == "__main__":
    main()

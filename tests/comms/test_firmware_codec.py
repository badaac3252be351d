"""The C99 reference codec (comms/firmware/) against the shared test vectors and the hash standards."""

import hashlib
import hmac
import json
import shutil
import subprocess
from pathlib import Path

import pytest

from sharkswarm.comms import frame as rf
from sharkswarm.comms.vectors import FIELDS, VECTORS_PATH, fields_to_frame, vector_keyring

FIRMWARE = VECTORS_PATH.parent
HARNESS = Path(__file__).with_name("rf_vector_harness.c")
STATUS = {"ok": 0, "cobs": 1, "length": 2, "crc": 3, "version": 4, "type": 5, "payload": 6, "unsigned": 7,
          "sender": 8, "broadcast": 9, "mac": 10, "replay": 11, "stale": 12, "not mine": 13, "unsynced": 16,
          "late": 17}
FIELD_ERROR = 14
pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")


@pytest.fixture(scope="module")
def run_c(tmp_path_factory):
    exe = tmp_path_factory.mktemp("rf") / "harness"
    subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Werror", f"-I{FIRMWARE}",
                    str(FIRMWARE / "rf_frame.c"), str(FIRMWARE / "rf_sha256.c"), str(HARNESS), "-o", str(exe)],
                   check=True)

    def run(lines):
        out = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True,
                             check=True, timeout=60)
        return out.stdout.splitlines()
    return run


def fields_line(d):
    return " ".join(str(d[k]) for k in FIELDS)


def parse_fields(text):
    return dict(zip(FIELDS, map(int, text.split())))


vectors = json.loads(VECTORS_PATH.read_text())
KEYS = vectors["keys"]


def key_of(fields):
    if fields["dst"] == rf.BROADCAST_ID:
        return KEYS["broadcast"]
    return KEYS[str(fields["dst"] if fields["dst"] <= rf.MAX_ROBOT_ID else fields["src"])]


# Official vectors: FIPS 180-4 examples (csrc.nist.gov, SHA256.pdf) and RFC 4231 test cases 1, 2, 6.
SHA256_OFFICIAL = [
    ("Q 616263", "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"),
    ("Q " + b"abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq".hex(),
     "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1"),
    ("A 1000000", "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0"),
    ("Q ", "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"),
]
HMAC_OFFICIAL = [
    (b"\x0b" * 20, b"Hi There", "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7"),
    (b"Jefe", b"what do ya want for nothing?", "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"),
    (b"\xaa" * 131, b"Test Using Larger Than Block-Size Key - Hash Key First",
     "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54"),
]


def test_c_sha256_and_hmac_match_the_official_vectors_and_hashlib(run_c):
    assert run_c([cmd for cmd, _ in SHA256_OFFICIAL]) == [want for _, want in SHA256_OFFICIAL]
    assert hashlib.sha256(b"a" * 1_000_000).hexdigest() == SHA256_OFFICIAL[2][1]
    got = run_c([f"H {k.hex()} {m.hex()}" for k, m, _ in HMAC_OFFICIAL])
    assert got == [want for _, _, want in HMAC_OFFICIAL]
    assert [hmac.new(k, m, hashlib.sha256).hexdigest() for k, m, _ in HMAC_OFFICIAL] == got


def test_c_encodes_and_decodes_vector_frames_with_pythons_mac(run_c):
    frames = vectors["frames"]
    encoded = run_c([f"E {key_of(v['fields'])} {fields_line(v['fields'])}" for v in frames])
    assert encoded == [v["wire"] for v in frames]
    decoded = run_c([f"D {v['wire']}" for v in frames])
    assert decoded == [f"OK {fields_line(v['fields'])} {v['mac']}" for v in frames]
    for v in frames:  # the MAC in the vectors is Python's hmac over the signed bytes
        f = fields_to_frame(v["fields"])
        assert hmac.new(bytes.fromhex(key_of(v["fields"])), rf.signed_bytes(f), hashlib.sha256).hexdigest()[:12] \
            == v["mac"]


def test_c_rejects_vector_frames_with_the_same_reason(run_c):
    rejects = vectors["rejects"]
    got = run_c([f"D {v['wire']}" for v in rejects])
    assert got == [f"ERR {STATUS[v['reason']]}" for v in rejects]


def test_c_stream_decoder_matches_vector_streams(run_c):
    for vec in vectors["streams"]:
        out = run_c([f"S {vec['bytes']}"])
        assert out[-1] == "END"
        frames = [parse_fields(line[2:]) for line in out if line.startswith("F ")]
        assert frames == vec["frames"], vec["name"]
        assert sum(line.startswith("R ") for line in out) == vec["rejected"], vec["name"]


def test_c_receiver_decides_and_tracks_the_host_clock_as_python_does(run_c):
    """The robot receiver sequence (robot 0; Python's FrameGuard decided each verdict and estimate):
    replayed, forged, unsigned, wrong-key, stale, unsynced and late frames, echoes that sync."""
    steps = vectors["receiver"]
    lines = [f"V 0 {vector_keyring().key_file(0).hex()}"]
    for s in steps:
        lines += [f"T {s['at']}", *(f"C {ts}" for ts in s["sent"]), f"W {s['wire']}", "G"]
    out = run_c(lines)
    assert out[0] == "OK"
    verdicts, clocks, current = [], [], []
    for line in out[1:]:
        if line == "END":
            verdicts.append(current)
            current = []
        elif line.startswith("G "):
            clocks.append([None if v == "-" else int(v) for v in line.split()[1:]])
        else:
            current.append(int(line.split()[-1]))
    assert verdicts == [[STATUS[s["verdict"]]] for s in steps]
    assert clocks == [s["host_clock"] for s in steps]


def test_c_loads_the_key_file_python_writes(run_c):
    out = run_c([f"K {vectors['key_file_robot_3']}", f"K {vectors['key_file_robot_3'][:-2]}00"])
    assert out[0] == f"OK 3 {KEYS['3']} {KEYS['broadcast']}"
    assert out[1] == f"ERR {STATUS['crc']}"


@pytest.mark.parametrize("change", [
    {"offset_mrad": -32768}, {"type": 0x81, "failsafe": 7}, {"version": 2}, {"version": 4}, {"type": 0x7E},
    {"timestamp": 1 << 48}, {"echo": 1 << 48},
])
def test_c_encode_refuses_out_of_range_fields(run_c, change):
    base = dict(vectors["frames"][1]["fields"])
    base.update(change)
    assert run_c([f"E {KEYS['3']} {fields_line(base)}"]) == [f"ERR {FIELD_ERROR}"]

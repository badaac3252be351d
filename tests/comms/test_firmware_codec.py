"""The C99 reference codec (comms/firmware/) against the shared test vectors."""

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from sharkswarm.comms.vectors import FIELDS, VECTORS_PATH

FIRMWARE = VECTORS_PATH.parent
HARNESS = Path(__file__).with_name("rf_vector_harness.c")
STATUS = {"cobs": 1, "length": 2, "crc": 3, "version": 4, "type": 5, "payload": 6}
pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")


@pytest.fixture(scope="module")
def run_c(tmp_path_factory):
    exe = tmp_path_factory.mktemp("rf") / "harness"
    subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Werror", f"-I{FIRMWARE}",
                    str(FIRMWARE / "rf_frame.c"), str(HARNESS), "-o", str(exe)], check=True)

    def run(lines):
        out = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True,
                             check=True, timeout=30)
        return out.stdout.splitlines()
    return run


def fields_line(d):
    return " ".join(str(d[k]) for k in FIELDS)


def parse_fields(text):
    return dict(zip(FIELDS, map(int, text.split())))


vectors = json.loads(VECTORS_PATH.read_text())


def test_c_encodes_and_decodes_vector_frames(run_c):
    frames = vectors["frames"]
    encoded = run_c([f"E {fields_line(v['fields'])}" for v in frames])
    assert encoded == [v["wire"] for v in frames]
    decoded = run_c([f"D {v['wire']}" for v in frames])
    assert decoded == [f"OK {fields_line(v['fields'])}" for v in frames]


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

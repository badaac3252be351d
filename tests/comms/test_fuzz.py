"""Fuzzing the signed RF format: mutated frames whose CRC is recomputed must fail on the MAC."""

import random
import shutil
import subprocess

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sharkswarm.comms import frame as rf
from sharkswarm.comms.vectors import key_for, sealed
import fuzz_rf  # benchmarks/fuzz_rf.py

needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32), st.lists(st.tuples(st.integers(0, 40), st.integers(1, 255)), min_size=1, max_size=4))
def test_no_edit_of_a_signed_frame_passes_the_receiver(seed, edits):
    f = fuzz_rf.random_frame(random.Random(seed))
    raw = bytearray(rf.cobs_decode(rf.encode(f, key_for(fuzz_rf.KEYS, f))[:-1]))
    body = raw[:-rf.CRC.size]
    for pos, xor in edits:
        body[pos % len(body)] ^= xor
    guard, decoder = fuzz_rf.fuzz_receiver(), rf.StreamDecoder()
    admitted = [g for g in decoder.feed(sealed(bytes(body))) if guard.admit(g, 0)]
    assert admitted == [] or bytes(body) == bytes(raw[:-rf.CRC.size])


def check(report):
    assert report["false_accepts"] == 0
    assert report["verdicts"].get("ok", 0) <= report["unchanged"]  # only unchanged frames get through
    assert report["verdicts"]["mac"] > report["frames"] // 5  # the first check to fail, for many
    # and every changed frame that still decodes fails the MAC, whichever check rejected it first
    assert report["decodable_changed"] > report["frames"] // 3 and report["mac_valid_changed"] == 0
    if "c_disagreements" in report:
        assert report["c_disagreements"] == 0 and report["c_false_accepts"] == 0


@needs_gcc
def test_two_thousand_mutated_frames_python_and_c_agree_and_none_is_accepted(tmp_path):
    check(fuzz_rf.run(2000, seed=1, c_verdicts=fuzz_rf.c_judge(fuzz_rf.build_harness(tmp_path))))


@pytest.mark.slow
@needs_gcc
def test_one_hundred_thousand_mutated_frames(tmp_path):
    """The figures in docs/rf-protocol.md, "Fuzzing" (python benchmarks/fuzz_rf.py --c)."""
    check(fuzz_rf.run(100_000, seed=0, c_verdicts=fuzz_rf.c_judge(fuzz_rf.build_harness(tmp_path))))


LIBFUZZER_DRIVER = r"""
#include <stddef.h>
#include <stdint.h>
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int main(void)
{
    uint8_t input[48];
    uint32_t x = 1;
    for (int run = 0; run < 20000; run++) {
        size_t n = (size_t)(run % 48);
        for (size_t k = 0; k < n; k++)
            input[k] = (uint8_t)((x = x * 1103515245u + 12345u) >> 16);
        LLVMFuzzerTestOneInput(input, n);
    }
    return 0;
}
"""


@needs_gcc
def test_the_libfuzzer_target_builds_and_runs_under_the_sanitizers(tmp_path):
    """tests/comms/rf_libfuzzer.c with gcc's ASan + UBSan and a driver of 20 000 inputs (clang's libFuzzer:
    `python benchmarks/fuzz_rf.py --libfuzzer 60`)."""
    driver, exe = tmp_path / "driver.c", tmp_path / "rf_fuzz"
    driver.write_text(LIBFUZZER_DRIVER)
    subprocess.run(["gcc", "-std=c99", "-g", "-O1", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
                    "-Wall", "-Wextra", "-Werror", f"-I{fuzz_rf.FIRMWARE}", *fuzz_rf.CODEC,
                    str(fuzz_rf.TESTS / "rf_libfuzzer.c"), str(driver), "-o", str(exe)], check=True)
    assert subprocess.run([str(exe)], capture_output=True, timeout=120).returncode == 0

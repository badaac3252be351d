"""Property tests of the RF frame codec (comms/frame.py)."""

import dataclasses
import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sharkswarm.comms import frame as rf
from sharkswarm.comms.vectors import VECTORS_PATH, fields_to_frame, frame_to_fields, key_for, vector_keyring

u16 = st.integers(0, 0xFFFF)
omega = u16.map(lambda q: q / rf.OMEGA_SCALE)
offset = st.integers(-0x7FFF, 0x7FFF).map(lambda q: q / rf.OFFSET_SCALE)
messages = st.one_of(
    st.builds(rf.SetCpg, omega, offset),
    st.just(rf.Stop()),
    st.just(rf.Heartbeat()),
    st.builds(rf.Telemetry, omega, offset, u16, st.sampled_from(rf.Failsafe), u16.map(lambda q: q / rf.BATTERY_SCALE)),
)
frames = st.builds(rf.Frame, st.integers(0, 255), st.integers(0, 255), u16, messages, st.integers(0, 255),
                   st.integers(0, rf.MAX_TIMESTAMP), st.integers(0, rf.MAX_TIMESTAMP))
no_deadline = settings(deadline=None)  # no per-example time limit: the test machine is shared
KEY = bytes(range(32))


def signed(f):
    """`f` as decode returns it: with its MAC."""
    return dataclasses.replace(f, mac=rf.frame_mac(KEY, f))


@no_deadline
@given(frames)
def test_round_trip_every_message(f):
    wire = rf.encode(f, KEY)
    assert wire.endswith(b"\x00") and b"\x00" not in wire[:-1]
    assert len(wire) <= rf.MAX_WIRE_SIZE
    assert rf.decode(wire) == signed(f)
    assert rf.mac_matches(KEY, rf.decode(wire)) and not rf.mac_matches(bytes(32), rf.decode(wire))


@no_deadline
@given(st.floats(0, 65.5), st.floats(-32.7, 32.7))
def test_set_cpg_quantises_to_the_wire_step(w, b):
    got = rf.decode(rf.encode(rf.Frame(1, rf.HOST_ID, 0, rf.SetCpg(w, b)), KEY)).msg
    assert abs(got.omega - w) <= 0.5 / rf.OMEGA_SCALE + 1e-12
    assert abs(got.offset - b) <= 0.5 / rf.OFFSET_SCALE + 1e-12


@pytest.mark.parametrize("frame", [
    rf.Frame(1, rf.HOST_ID, 0, rf.SetCpg(-0.1, 0.0)), rf.Frame(1, rf.HOST_ID, 0, rf.SetCpg(float("nan"), 0.0)),
    rf.Frame(1, rf.HOST_ID, 0, rf.SetCpg(1.0, 40.0)), rf.Frame(1, rf.HOST_ID, 0, rf.Stop(), timestamp=1 << 48),
    rf.Frame(1, rf.HOST_ID, 0, rf.Stop(), echo=1 << 48),
    rf.Frame(1, rf.HOST_ID, 0, rf.Stop(), link_id=256), rf.Frame(1, rf.HOST_ID, 1 << 16, rf.Stop()),
    rf.Frame(256, rf.HOST_ID, 0, rf.Stop()),
])
def test_out_of_range_fields_are_not_encoded(frame):
    with pytest.raises(ValueError):
        rf.encode(frame, KEY)


def test_a_key_of_the_wrong_size_is_refused():
    with pytest.raises(ValueError, match="32 bytes"):
        rf.encode(rf.Frame(1, rf.HOST_ID, 0, rf.Stop()), b"short")


@settings(max_examples=300, deadline=None)
@given(frames, st.data())
def test_every_frame_with_corrupted_bytes_is_rejected(f, data):
    wire = bytearray(rf.encode(f, KEY))
    positions = data.draw(st.sets(st.integers(0, len(wire) - 1), min_size=1, max_size=4))
    for p in positions:
        wire[p] ^= data.draw(st.integers(1, 255))
    dec = rf.StreamDecoder()
    assert dec.feed(bytes(wire) + b"\x00") == []


garbage = st.binary(max_size=60)


@no_deadline
@given(st.lists(st.tuples(garbage, frames), max_size=8), st.data())
def test_garbage_with_interleaved_frames_yields_exactly_the_frames(pairs, data):
    stream = b"".join(g + b"\x00" + rf.encode(f, KEY) for g, f in pairs) + data.draw(garbage)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=5)))
    dec = rf.StreamDecoder()
    got = [fr for a, b in zip([0] + cuts, cuts + [len(stream)]) for fr in dec.feed(stream[a:b])]
    assert got == [signed(f) for _, f in pairs]


@no_deadline
@given(garbage, frames, frames)
def test_decoder_resynchronises_within_one_frame(junk, first, second):
    got = rf.StreamDecoder().feed(junk + rf.encode(first, KEY) + rf.encode(second, KEY))
    assert got[-1:] == [signed(second)]
    assert got in ([signed(second)], [signed(first), signed(second)])


def test_oversized_chunk_is_dropped_and_counted():
    dec = rf.StreamDecoder()
    f = rf.Frame(2, rf.HOST_ID, 5, rf.Heartbeat())
    assert dec.feed(b"\x01" * 500 + b"\x00" + rf.encode(f, KEY)) == [signed(f)]
    assert dec.rejected == {"length": 1}


def test_a_long_zero_free_run_is_never_buffered():
    """A 50 MiB read without a delimiter: held bytes stay below one frame, and it counts as one reject."""
    dec = rf.StreamDecoder()
    run = b"\x01" * (50 << 20)
    assert dec.feed(run) == [] and len(dec._buf) == 0 and dec._overflow
    f = rf.Frame(2, rf.HOST_ID, 5, rf.Heartbeat())
    assert dec.feed(b"\x02" * 10 + b"\x00" + rf.encode(f, KEY)) == [signed(f)]
    assert dec.rejected == {"length": 1}
    for k in range(0, 200, 7):  # a run split across many reads also never holds more than a frame
        dec.feed(b"\x03" * k)
        assert len(dec._buf) <= rf.MAX_WIRE_SIZE - 1


vectors = json.loads(VECTORS_PATH.read_text())


@pytest.mark.parametrize("vec", vectors["frames"], ids=lambda v: v["wire"][:16])
def test_python_codec_matches_vector_frames(vec):
    f = fields_to_frame(vec["fields"])
    assert rf.encode(f, key_for(vector_keyring(), f)).hex() == vec["wire"]
    decoded = rf.decode(bytes.fromhex(vec["wire"]))
    assert frame_to_fields(decoded) == vec["fields"] and decoded.mac.hex() == vec["mac"]


@pytest.mark.parametrize("vec", vectors["rejects"], ids=lambda v: v["name"])
def test_python_codec_rejects_vector_frames(vec):
    with pytest.raises(rf.FrameError) as err:
        rf.decode(bytes.fromhex(vec["wire"]))
    assert err.value.reason == vec["reason"]


@pytest.mark.parametrize("vec", vectors["streams"], ids=lambda v: v["name"])
def test_python_stream_decoder_matches_vector_streams(vec):
    dec = rf.StreamDecoder()
    got = dec.feed(bytes.fromhex(vec["bytes"]))
    assert [frame_to_fields(f) for f in got] == vec["frames"]
    assert sum(dec.rejected.values()) == vec["rejected"]

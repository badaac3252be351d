"""Bus schemas: round trips, and every malformed payload is a SchemaError, never a crash."""

import logging

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sharkswarm.comms import schemas as s

f32 = st.floats(-1e3, 1e3, width=32)
stamp = st.floats(0, 1e6)
robot = st.integers(0, s.MAX_ROBOTS - 1)
poses = st.builds(s.RobotPose, robot, f32, f32, st.floats(-3.0, 3.0, width=32), f32, f32, st.booleans())
messages = st.one_of(
    st.builds(s.Tracks, stamp, st.integers(0, 2**32 - 1), st.lists(poses, max_size=7).map(tuple)),
    st.builds(s.Command, stamp, robot, st.integers(0, 2**32 - 1), st.floats(0, 10, width=32), f32),
    st.builds(s.RobotTelemetry, stamp, robot, st.floats(0, 10, width=32), f32, st.integers(0, 0xFFFF),
              st.integers(0, 3), st.floats(0, 20, width=32)),
    st.builds(s.Event, stamp, st.sampled_from(s.EventKind), st.integers(-1, 63), st.text(max_size=60)),
)
no_deadline = settings(deadline=None)  # no per-example time limit: the test machine is shared


@no_deadline
@given(messages)
def test_round_trip(msg):
    assert s.decode(s.encode(msg), type(msg)) == msg


@no_deadline
@given(messages)
def test_json_round_trip_matches_the_schema_derived_from_the_same_fields(msg):
    import json

    data = json.loads(json.dumps(s.to_dict(msg)))
    assert s.from_dict(type(msg), data) == msg
    schema = s.json_schema(type(msg))
    assert set(schema["properties"]) == set(data) and schema["title"] == f"sharkswarm.{type(msg).__name__}"


def test_tracks_of_six_robots_are_compact():
    tracks = s.Tracks(0.0, 0, tuple(s.RobotPose(i, 0, 0, 0) for i in range(7)))
    assert len(s.encode(tracks)) == 4 + 13 + 7 * 22


@no_deadline
@given(messages, st.data())
def test_truncated_or_extended_payloads_are_rejected(msg, data):
    payload = s.encode(msg)
    cut = data.draw(st.integers(0, len(payload) - 1))
    with pytest.raises(s.SchemaError):
        s.decode(payload[:cut], type(msg))
    if not isinstance(msg, (s.Tracks, s.Event)) or data.draw(st.booleans()):
        with pytest.raises(s.SchemaError):
            s.decode(payload + b"\x00" * data.draw(st.integers(1, 30)), type(msg))


@no_deadline
@given(st.binary(max_size=200))
def test_random_bytes_never_crash(payload):
    try:
        s.decode(payload)
    except s.SchemaError:
        pass


@pytest.mark.parametrize("payload, reason", [
    (b"XX\x01\x02" + bytes(25), "magic"),
    (b"SK\x02\x02" + bytes(25), "version"),
    (s.encode(s.Event(0.0, s.EventKind.STOP)), "kind"),  # an event where a command is expected
    (s.encode(s.Command(0.0, 1, 0, 1.0, 0.0))[:-1], "length"),
    (s.encode(s.Command(0.0, 1, 0, -1.0, 0.0)), "value"),
    (s.encode(s.Command(0.0, 1, 0, float("nan"), 0.0)), "value"),
    (s.encode(s.Command(0.0, 99, 0, 1.0, 0.0)), "value"),
])
def test_rejection_reasons(payload, reason):
    with pytest.raises(s.SchemaError) as err:
        s.decode(payload, s.Command)
    assert err.value.reason == reason


def test_receiver_counts_drops_and_logs_once_per_source(caplog):
    got = []
    rx = s.Receiver(s.Command, got.append)
    good = s.Command(1.0, 2, 3, 1.0, 0.1)
    with caplog.at_level(logging.WARNING, logger="sharkswarm.comms.schemas"):
        for _ in range(3):
            rx(b"SK\x09\x02", "robots/2/command")
        rx(b"SK", "robots/3/command")
        rx(s.encode(good), "robots/2/command")
    assert got == [s.decode(s.encode(good))]
    assert rx.dropped == {"version": 3, "length": 1}
    assert len(caplog.records) == 2


def test_receiver_drops_a_payload_naming_another_robot_than_its_key():
    got, refused = [], []
    rx = s.Receiver(s.Command, got.append)
    rx.robot_of = lambda key: int(key.split("/")[1])
    rx.on_dropped = lambda err, key: refused.append((err.reason, key))
    rx(s.encode(s.Command(1.0, 0, 1, 1.0, 0.1)), "robots/1/command")  # robot 1's key, robot 0's payload
    rx(s.encode(s.Command(1.0, 1, 2, 1.0, 0.1)), "robots/1/command")
    assert [c.robot_id for c in got] == [1] and rx.dropped == {"key": 1}
    assert refused == [("key", "robots/1/command")]

"""The Foxglove view: recorded channels, the live WebSocket server and a killed run's recovery,
each decoded with the standard `mcap` reader and Foxglove's own schemas."""

import base64
import importlib
import json
import math
import os
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import NonSeekingReader, make_reader
from websockets.sync.client import connect

from sharkswarm.comms import schemas
from sharkswarm.runtime.record import foxglove as fx
from sharkswarm.runtime.shell.cli import main
from sharkswarm.runtime.config import mock_config
from sharkswarm.runtime.run.episodes import Run
from sharkswarm.runtime.record.recording import BUS_FILE, LAYOUT_METADATA, UNFINISHED_SUFFIX, is_complete, read_messages
from sharkswarm.hil.camera import true_calibration
from sharkswarm.runtime.nodes.team import Team
from sharkswarm.runtime.nodes.tracking import mock_rig

FOXGLOVE_TOPICS = {fx.IMAGE, fx.CALIBRATION, fx.TF, fx.SCENE, fx.LOG,
                   *(t for i in range(3) for t in fx.robot_topics(i))}  # 2 pursuers and the evader


def foxglove_class(schema_name: str):
    """The message class of a well-known Foxglove schema, from foxglove-schemas-protobuf."""
    name = schema_name.removeprefix("foxglove.")
    return getattr(importlib.import_module(f"foxglove_schemas_protobuf.{name}_pb2"), name)


def embedded_class(schema_name: str, descriptor_set: bytes):
    """The message class described by the schema the file (or the server) carries."""
    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(descriptor_set).file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def decode(encoding: str, schema_name: str, schema_data: bytes, data: bytes):
    """A Foxglove channel's message: protobuf with the well-known schema (checked equal to the embedded
    schema's decode), or JSON with every field its JSON Schema names."""
    if encoding == "protobuf":
        msg = foxglove_class(schema_name).FromString(data)
        assert embedded_class(schema_name, schema_data).FromString(data).SerializeToString(deterministic=True) \
            == msg.SerializeToString(deterministic=True)
        return msg
    assert encoding == "json"
    msg = json.loads(data)
    assert set(msg) == set(json.loads(schema_data)["properties"])
    return msg


def check_content(by_topic: dict, pursuers=(0, 1), evader=2):
    image = by_topic[fx.IMAGE][-1]
    assert image.format == "jpeg" and image.frame_id == fx.CAMERA_FRAME
    assert cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_UNCHANGED).shape[:2] == (540, 960)
    calibration = by_topic[fx.CALIBRATION][-1]
    assert (calibration.width, calibration.height) == (960, 540) and len(calibration.K) == 9
    children = {t.child_frame_id for m in by_topic[fx.TF] for t in m.transforms}
    assert children == {fx.CAMERA_FRAME, *(fx.robot_frame(i) for i in (*pursuers, evader))}
    entities = {e.id: e for m in by_topic[fx.SCENE] for e in m.entities}
    assert {f"capture_{i}" for i in pursuers} <= set(entities) and f"capture_{evader}" not in entities
    assert {"pool", *(fx.robot_frame(i) for i in (*pursuers, evader))} <= set(entities)
    assert all(e.frame_id == fx.POOL_FRAME for e in entities.values())
    assert all(m.message.split(":")[0] in schemas.EventKind.__members__ for m in by_topic[fx.LOG])
    command = by_topic[fx.robot_topics(0)[0]][-1]
    assert command["omega"] >= 0 and command["seq"] >= 0 and command["robot_id"] in (0, 1, 2)


def test_capture_circles_and_robots_in_the_pool_frame():
    config = mock_config(2)
    team = Team.from_config(config, 0.1)
    view = fx.FoxgloveView(team, true_calibration(mock_rig(config)))
    poses = (schemas.RobotPose(0, 0.2, 0.0, 0.5), schemas.RobotPose(1, -0.45, 0.0, 0.0, measured=False),
             schemas.RobotPose(2, 0.0, 0.0, 0.0))
    before = dict(view.tracks(schemas.Tracks(1.0, 7, poses), 1_500_000_000))  # within R_c, not yet captured
    circle = {e.id: e for e in foxglove_class("foxglove.SceneUpdate").FromString(before[fx.SCENE]).entities}
    assert circle["capture_0"].lines[0].color.g == pytest.approx(0.85)  # yellow: red is the supervisor's word
    view.message(schemas.Event(1.0, schemas.EventKind.CAPTURE, 0, "pursuer 0 within 0.200 m"), 1_500_000_000)
    records = dict(view.tracks(schemas.Tracks(1.0, 7, poses), 1_500_000_000))
    update = foxglove_class("foxglove.SceneUpdate").FromString(records[fx.SCENE])
    entities = {e.id: e for e in update.entities}
    red, yellow = entities["capture_0"].lines[0].color, entities["capture_1"].lines[0].color
    assert (red.r, red.g) == pytest.approx((1.0, 0.1)) and (yellow.r, yellow.g) == pytest.approx((1.0, 0.85))
    circle = entities["capture_0"].lines[0]
    assert (circle.pose.position.x, circle.pose.position.y) == pytest.approx((0.2, 0.0))
    assert [math.hypot(p.x, p.y) for p in circle.points] == pytest.approx([0.3] * fx.CIRCLE_POINTS)
    assert entities["robot_1"].arrows[0].color.a < 1.0  # coasting
    assert entities["robot_0"].arrows[0].pose.orientation.z == pytest.approx(math.sin(0.25))
    assert update.entities[0].timestamp.seconds == 1 and update.entities[0].timestamp.nanos == 500_000_000
    # A robot that is no longer tracked is deleted from the scene.
    update = foxglove_class("foxglove.SceneUpdate").FromString(
        dict(view.tracks(schemas.Tracks(1.1, 8, poses[:2]), 1_600_000_000))[fx.SCENE])
    assert {d.id for d in update.deletions} == {"robot_2", "capture_2"}
    # The mock camera: 3 m above the pool centre, looking down.
    rotation, position = fx.camera_pose(true_calibration(mock_rig(config)))
    assert position == pytest.approx([0.0, 0.0, 3.0], abs=1e-6)
    assert rotation @ np.array([0.0, 0.0, 1.0]) == pytest.approx([0.0, 0.0, -1.0], abs=1e-6)


def test_a_recording_decodes_on_every_channel_with_the_standard_reader(tmp_path, policy_path):
    run = Run(mock_config(2, policy={"pursuer": str(policy_path)}, pool={"horizon_s": 3.0}), tmp_path,
                  print_fn=lambda s: None)
    run.run(1)
    run.close()
    by_topic: dict = {}
    own = 0
    with open(tmp_path / BUS_FILE, "rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages():
            if "key" in channel.metadata:  # the project's own channels, unchanged
                assert schema.name.startswith("sharkswarm.") and channel.message_encoding == "json"
                own += 1
                continue
            by_topic.setdefault(channel.topic, []).append(
                decode(channel.message_encoding, schema.name, schema.data, message.data))
    assert set(by_topic) == FOXGLOVE_TOPICS
    check_content(by_topic)
    # Every frame's image and every Tracks' scene were written; replay still reads its own channels.
    tracks = [m for _, m in read_messages(tmp_path / BUS_FILE) if isinstance(m, schemas.Tracks)]
    assert len(by_topic[fx.IMAGE]) == len(by_topic[fx.SCENE]) == len(tracks) and own > len(tracks)
    assert run.session.foxglove.dropped_frames == 0 and run.session.foxglove.errors == 0
    # The layout travels in the file (Foxglove opens the recording with it) and is the one docs/ ships.
    with open(tmp_path / BUS_FILE, "rb") as stream:
        metadata = {m.name: m.metadata for m in make_reader(stream).iter_metadata()}
    shipped = json.loads((Path(__file__).parents[2] / "docs" / "foxglove-layout.json").read_text())
    assert json.loads(metadata[LAYOUT_METADATA][""]) == shipped, \
        "docs/foxglove-layout.json is stale: python -m sharkswarm.runtime.record.foxglove > docs/foxglove-layout.json"
    panels = json.dumps(shipped)
    assert all(topic in panels for topic in (fx.SCENE, fx.IMAGE, fx.CALIBRATION, fx.LOG, "/robots/2/command"))


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_a_websocket_client_receives_every_advertised_channel(tmp_path, policy_path):
    # Episodes of 2 s, so that an episode START reaches /log soon after the client subscribes.
    config = tmp_path / "pool.toml"
    config.write_text(mock_config(2, policy={"pursuer": str(policy_path)}, pool={"horizon_s": 2.0}).to_toml())
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "sharkswarm.runtime.shell.cli", "run", "--config", str(config),
                             "--episodes", "50", "--realtime", "--foxglove", f"127.0.0.1:{port}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 90
        while True:
            assert proc.poll() is None, proc.stderr.read().decode()
            try:
                ws = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"],
                             open_timeout=2)
                break
            except OSError:
                assert time.monotonic() < deadline, "the Foxglove server did not come up"
                time.sleep(0.2)
        with ws:
            channels = {}
            while set(c["topic"] for c in channels.values()) != FOXGLOVE_TOPICS:
                assert time.monotonic() < deadline
                op = json.loads(ws.recv(timeout=10))
                if op["op"] == "advertise":
                    channels.update({c["id"]: c for c in op["channels"]})
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": i, "channelId": i} for i in channels]}))
            by_topic: dict = {}
            while set(by_topic) != FOXGLOVE_TOPICS:
                assert time.monotonic() < deadline, f"no message on {FOXGLOVE_TOPICS - set(by_topic)}"
                frame = ws.recv(timeout=10)
                if isinstance(frame, str):
                    continue
                assert frame[0] == 1  # MessageData: subscription id u32, log time u64, payload
                subscription, _ = struct.unpack_from("<IQ", frame, 1)
                c = channels[subscription]
                schema = base64.b64decode(c["schema"]) if c["schemaEncoding"] == "protobuf" else c["schema"].encode()
                by_topic.setdefault(c["topic"], []).append(decode(c["encoding"], c["schemaName"], schema, frame[13:]))
        check_content(by_topic)
    finally:
        proc.send_signal(signal.SIGINT)  # E-stop: the run ends and closes the server
        try:
            assert proc.wait(timeout=60) == 0, proc.stderr.read().decode()
        finally:
            proc.kill()
            proc.wait()


def test_a_sigkilled_run_recovers_into_a_file_the_standard_reader_opens(tmp_path, policy_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "sharkswarm.runtime.shell.cli", "run", "--mock", "--policy",
                             str(policy_path), "--episodes", "5", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 90
        while not ((out / BUS_FILE).exists() and (out / BUS_FILE).stat().st_size > 1_000_000):
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.1)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    path = out / BUS_FILE
    assert not is_complete(path)
    with open(path, "rb") as stream:  # what can be read sequentially up to the cut
        before = 0
        try:
            for _ in NonSeekingReader(stream).iter_messages(log_time_order=False):
                before += 1
        except Exception:  # noqa: BLE001 - the cut
            pass
    assert main(["recover", str(out)]) == 0
    assert (out / (BUS_FILE + UNFINISHED_SUFFIX)).is_file() and is_complete(path)
    by_topic: dict = {}
    count = 0
    with open(path, "rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages():
            count += 1
            if "key" not in channel.metadata:
                by_topic.setdefault(channel.topic, []).append(
                    decode(channel.message_encoding, schema.name, schema.data, message.data))
    assert count == before > 100
    assert {fx.IMAGE, fx.TF, fx.SCENE, fx.LOG} <= set(by_topic)
    assert main(["recover", str(out)]) == 0  # complete now: nothing to do


def test_foxglove_addresses_and_topics():
    assert fx.parse_address("") == ("127.0.0.1", 8765)
    assert fx.parse_address(":9000") == ("127.0.0.1", 9000)
    assert fx.parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert fx.parse_address("localhost") == ("localhost", 8765)
    with pytest.raises(ValueError, match="not a number"):
        fx.parse_address("127.0.0.1:http")
    with pytest.raises(ValueError, match="out of range"):
        fx.parse_address(":70000")
    assert main(["run", "--mock", "--foxglove", "127.0.0.1:http"]) == 2  # before any node starts
    config = mock_config(2)
    view = fx.FoxgloveView(Team.from_config(config, 0.1), true_calibration(mock_rig(config)))
    assert view.topics_of(schemas.Command(0.0, 1, 0, 1.0, 0.0)) == ("/robots/1/command",)
    assert view.topics_of(schemas.RobotTelemetry(0.0, 2, 1.0, 0.0, 0, 1, 7.4)) == ("/robots/2/telemetry",)
    for msg in (schemas.Command(0.0, 1, 0, 1.0, 0.0), schemas.RobotTelemetry(0.0, 2, 1.0, 0.0, 0, 1, 7.4),
                schemas.Event(0.0, schemas.EventKind.STOP, -1, "x"), schemas.Tracks(0.0, 0, ())):
        assert [t for t, _ in view.message(msg, 0)] == list(view.topics_of(msg))
    server = fx.LiveServer([fx.LOG], port=0)
    try:
        with pytest.raises(OSError, match=f"127.0.0.1:{server.port}"):
            fx.LiveServer([fx.LOG], port=server.port)
    finally:
        server.close()

"""The pool in Foxglove: bus messages and camera frames as Foxglove's well-known schemas.

Channels (fixed topics, so docs/foxglove-layout.json fits every pool; frame ids `pool`,
`robot_<id>`, `camera`; every message timestamp is its log time, wall-clock ns):

    /camera/image            foxglove.CompressedImage    the camera frame as JPEG
    /camera/calibration      foxglove.CameraCalibration  its intrinsics (when the calibration has them)
    /tf                      foxglove.FrameTransforms    pool → robot_<id>, pool → camera
    /scene                   foxglove.SceneUpdate        pool walls; each robot an arrow and a label;
                                                         R_c around each pursuer, red for the capturer
                                                         of the supervisor's CAPTURE, yellow with the
                                                         evader within 0.5 m
    /robots/<id>/command     JSON                        the bus's Command (comms/schemas.py): omega (Hz),
                                                         offset (rad), seq: the Plot panel's
    /robots/<id>/telemetry   JSON                        the bus's RobotTelemetry: applied ω, b, battery…
    /log                     foxglove.Log                supervisor events

`FoxgloveView` turns a message into (topic, payload) records; `FoxglovePublisher` runs it on
its own thread — the bus callbacks and the camera loop only enqueue, so the control loop
never waits on a JPEG encode or a client — and hands every record to its sinks: the run
folder's bus.mcap (recording.BusRecorder) and the live WebSocket server (`LiveServer`).
"""

from __future__ import annotations

import json
import logging
import math
import queue
import threading
import time
from dataclasses import dataclass
from typing import Callable, Protocol

import cv2
import foxglove
import numpy as np
from foxglove import messages as fm

from sharkswarm.calibration import Calibration
from sharkswarm.comms import schemas
from sharkswarm.comms.schemas import EventKind
from sharkswarm.vision import Frame

from ..nodes.events import EpisodeStart
from ..nodes.team import Team

log = logging.getLogger(__name__)

NEAR_M = 0.5  # capture circle yellow with the evader within this distance (red: the supervisor's capturer)
DEFAULT_PORT = 8765  # Foxglove's default WebSocket port
JPEG_QUALITY = 80
CIRCLE_POINTS = 48
QUEUE_SIZE = 256  # enqueued messages and frames; beyond it a frame is dropped (and counted)
DEFER_S = 0.015  # the view handles an item this long after it came: after the control path's p99 budget,
                 # so that encoding runs between camera frames, not beside the agents' step
IMAGE, CALIBRATION, TF, SCENE, LOG = "/camera/image", "/camera/calibration", "/tf", "/scene", "/log"
POOL_FRAME, CAMERA_FRAME = "pool", "camera"

_PROTOBUF = {topic: cls for topic, cls in ((IMAGE, fm.CompressedImage), (CALIBRATION, fm.CameraCalibration),
                                           (TF, fm.FrameTransforms), (SCENE, fm.SceneUpdate), (LOG, fm.Log))}
_LOG_LEVEL = {EventKind.START: fm.LogLevel.Info, EventKind.CAPTURE: fm.LogLevel.Info,
              EventKind.STOP: fm.LogLevel.Warning, EventKind.SAFETY: fm.LogLevel.Warning,
              EventKind.ESTOP: fm.LogLevel.Error}


def robot_frame(robot_id: int) -> str:
    return f"robot_{robot_id}"


@dataclass(frozen=True)
class ChannelSpec:
    """One Foxglove channel: topic, message encoding and its schema (name, encoding, data)."""

    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes


def channel_spec(topic: str) -> ChannelSpec:
    """The channel of a Foxglove topic (a protobuf well-known schema, or JSON for commands and telemetry)."""
    cls = _PROTOBUF.get(topic)
    if cls is not None:
        schema = cls.get_schema()
        return ChannelSpec(topic, "protobuf", schema.name, schema.encoding, schema.data)
    schema = schemas.json_schema(schemas.Command if topic.endswith("/command") else schemas.RobotTelemetry)
    return ChannelSpec(topic, "json", schema["title"], "jsonschema", json.dumps(schema).encode())


def robot_topics(robot_id: int) -> tuple[str, str]:
    return f"/robots/{robot_id}/command", f"/robots/{robot_id}/telemetry"


def _stamp(ns: int) -> fm.Timestamp:
    return fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def _yaw(heading: float) -> fm.Quaternion:
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(heading / 2), w=math.cos(heading / 2))


def _color(r: float, g: float, b: float, a: float = 1.0) -> fm.Color:
    return fm.Color(r=r, g=g, b=b, a=a)


def _rotation_quaternion(r: np.ndarray) -> fm.Quaternion:
    """A unit quaternion of a 3x3 rotation matrix."""
    w = math.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1.0 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    return fm.Quaternion(x=x, y=y, z=z, w=w)


def camera_pose(calibration: Calibration) -> tuple[np.ndarray, np.ndarray] | None:
    """(R, t): the camera's orientation and position in the pool frame, from the intrinsics and the
    pool-plane homography (K⁻¹·H = λ[r1 r2 t]); None without both."""
    if calibration.intrinsics is None or calibration.pool is None:
        return None
    m = np.linalg.inv(calibration.intrinsics.camera_matrix) @ np.linalg.inv(calibration.pool.homography)
    m = m / np.linalg.norm(m[:, 0])
    if m[2, 2] < 0:  # the pool lies in front of the camera
        m = -m
    u, _, vt = np.linalg.svd(np.column_stack([m[:, 0], m[:, 1], np.cross(m[:, 0], m[:, 1])]))
    rotation = u @ vt  # pool → camera
    return rotation.T, -rotation.T @ m[:, 2]


class FoxgloveView:
    """Converts the pool's messages and frames to Foxglove records (topic, payload bytes)."""

    def __init__(self, team: Team, calibration: Calibration):
        self.team, self.calibration = team, calibration
        self.layout_json = layout(team.ids, team.evader_id).to_json()
        rc = team.world.capture_radius
        self._circle = [fm.Point3(x=rc * math.cos(a), y=rc * math.sin(a), z=0.0)
                        for a in np.linspace(0.0, 2 * math.pi, CIRCLE_POINTS, endpoint=False)]  # about its centre
        self.half_size = team.world.half_size
        self.capturer: int | None = None  # of the supervisor's CAPTURE in this episode (its circle is red)
        self.topics = [IMAGE, TF, SCENE, LOG, *(t for i in team.ids for t in robot_topics(i))]
        pose = camera_pose(calibration)
        self._camera = None if pose is None else fm.FrameTransform(
            parent_frame_id=POOL_FRAME, child_frame_id=CAMERA_FRAME,
            translation=fm.Vector3(x=float(pose[1][0]), y=float(pose[1][1]), z=float(pose[1][2])),
            rotation=_rotation_quaternion(pose[0]))
        if calibration.intrinsics is not None:
            self.topics.insert(1, CALIBRATION)

    # ---- camera -----------------------------------------------------------------------
    def frame(self, frame: Frame, log_time: int) -> list[tuple[str, bytes]]:
        ok, jpeg = cv2.imencode(".jpg", frame.image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        if not ok:
            raise ValueError(f"frame {frame.index}: JPEG encoding failed")
        ts = _stamp(log_time)
        out = [(IMAGE, fm.CompressedImage(timestamp=ts, frame_id=CAMERA_FRAME, data=jpeg.tobytes(),
                                          format="jpeg").encode())]
        intrinsics = self.calibration.intrinsics
        if intrinsics is not None:
            k = [float(v) for v in intrinsics.camera_matrix.reshape(-1)]
            width, height = frame.size
            out.append((CALIBRATION, fm.CameraCalibration(
                timestamp=ts, frame_id=CAMERA_FRAME, width=width, height=height, distortion_model="plumb_bob",
                D=[float(v) for v in np.ravel(intrinsics.dist_coeffs)], K=k, R=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
                P=k[0:3] + [0.0] + k[3:6] + [0.0] + k[6:9] + [0.0]).encode()))
        return out

    # ---- bus messages -----------------------------------------------------------------
    def topics_of(self, msg: schemas.Message) -> tuple[str, ...]:
        """The Foxglove topics `message(msg)` writes."""
        if isinstance(msg, schemas.Tracks):
            return TF, SCENE
        if isinstance(msg, schemas.Event):
            return (LOG,)
        return (robot_topics(msg.robot_id)[isinstance(msg, schemas.RobotTelemetry)],)

    def message(self, msg: schemas.Message, log_time: int) -> list[tuple[str, bytes]]:
        if isinstance(msg, schemas.Tracks):
            return self.tracks(msg, log_time)
        if isinstance(msg, (schemas.Command, schemas.RobotTelemetry)):  # the bus message itself, as JSON
            return [(self.topics_of(msg)[0], json.dumps(schemas.to_dict(msg)).encode())]
        if isinstance(msg, schemas.Event):
            if msg.kind == EventKind.CAPTURE:
                self.capturer = msg.robot_id
            elif EpisodeStart.of(msg) is not None:
                self.capturer = None
            who = "supervisor" if msg.robot_id < 0 else robot_frame(msg.robot_id)
            return [(LOG, fm.Log(timestamp=_stamp(log_time), level=_LOG_LEVEL.get(msg.kind, fm.LogLevel.Info),
                                 message=f"{msg.kind.name}: {msg.text}", name=who).encode())]
        raise TypeError(f"no Foxglove view of {type(msg).__name__}")

    def tracks(self, tracks: schemas.Tracks, log_time: int) -> list[tuple[str, bytes]]:
        ts = _stamp(log_time)
        by_id = {p.robot_id: p for p in tracks.robots}
        transforms = [fm.FrameTransform(timestamp=ts, parent_frame_id=POOL_FRAME, child_frame_id=robot_frame(p.robot_id),
                                        translation=fm.Vector3(x=p.x, y=p.y, z=0.0), rotation=_yaw(p.heading))
                      for p in tracks.robots]
        if self._camera is not None:
            transforms.append(self._camera)
        evader = by_id.get(self.team.evader_id)
        entities = [self._walls(ts)]
        for p in tracks.robots:
            entities.append(self._robot(p, ts))
            if p.robot_id != self.team.evader_id and p.robot_id in self.team.ids:
                gap = None if evader is None else math.hypot(p.x - evader.x, p.y - evader.y)
                entities.append(self._capture_circle(p, gap, ts))
        gone = [i for i in self.team.ids if i not in by_id]
        deletions = [fm.SceneEntityDeletion(timestamp=ts, type=fm.SceneEntityDeletionType.MatchingId, id=entity)
                     for i in gone for entity in (robot_frame(i), f"capture_{i}")]
        return [(TF, fm.FrameTransforms(transforms=transforms).encode()),
                (SCENE, fm.SceneUpdate(deletions=deletions, entities=entities).encode())]

    def _walls(self, ts) -> fm.SceneEntity:
        h = self.half_size
        corners = [fm.Point3(x=x, y=y, z=0.0) for x, y in ((-h, -h), (h, -h), (h, h), (-h, h))]
        return fm.SceneEntity(timestamp=ts, frame_id=POOL_FRAME, id="pool", lines=[fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineLoop, thickness=0.03, points=corners, color=_color(0.6, 0.6, 0.6))])

    def _robot(self, p: schemas.RobotPose, ts) -> fm.SceneEntity:
        evader = p.robot_id == self.team.evader_id
        alpha = 1.0 if p.measured else 0.4  # coasting: predicted by the tracker, not seen
        color = _color(1.0, 0.5, 0.1, alpha) if evader else _color(0.2, 0.5, 1.0, alpha)
        pose = fm.Pose(position=fm.Vector3(x=p.x, y=p.y, z=0.05), orientation=_yaw(p.heading))
        label = f"{'evader' if evader else 'pursuer'} {p.robot_id}" + ("" if p.measured else " (coasting)")
        return fm.SceneEntity(
            timestamp=ts, frame_id=POOL_FRAME, id=robot_frame(p.robot_id),
            arrows=[fm.ArrowPrimitive(pose=pose, shaft_length=0.2, shaft_diameter=0.06, head_length=0.1,
                                      head_diameter=0.12, color=color)],
            texts=[fm.TextPrimitive(pose=fm.Pose(position=fm.Vector3(x=p.x, y=p.y, z=0.3),
                                                 orientation=_yaw(0.0)),
                                    billboard=True, font_size=14.0, scale_invariant=True,
                                    color=_color(1.0, 1.0, 1.0), text=label)])

    def _capture_circle(self, p: schemas.RobotPose, gap: float | None, ts) -> fm.SceneEntity:
        if p.robot_id == self.capturer:
            color = _color(1.0, 0.1, 0.1)
        elif gap is not None and gap <= NEAR_M:
            color = _color(1.0, 0.85, 0.1)
        else:
            color = _color(0.3, 0.9, 0.4, 0.6)
        pose = fm.Pose(position=fm.Vector3(x=p.x, y=p.y, z=0.01), orientation=_yaw(0.0))
        return fm.SceneEntity(timestamp=ts, frame_id=POOL_FRAME, id=f"capture_{p.robot_id}", lines=[
            fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineLoop, pose=pose, thickness=0.02,
                             points=self._circle, color=color)])


def layout(robot_ids, evader_id: int):
    """The Foxglove layout of docs/foxglove-layout.json for these robots (`foxglove.layouts`): the pool from
    above (3D), the camera, commanded ω and b per robot, the supervisor's log."""
    from foxglove import layouts as fl

    def plot(field: str, label: str):
        return fl.PlotPanel(title=label, config=fl.PlotConfig(show_legend=True, paths=[
            fl.PlotSeries(value=f"{robot_topics(i)[0]}.{field}",
                          label=f"{'evader' if i == evader_id else 'pursuer'} {i}") for i in robot_ids]))

    pool = fl.ThreeDeePanel(title="pool (from above)", config=fl.ThreeDeeConfig(
        follow_tf=POOL_FRAME,
        topics={SCENE: fl.BaseRendererSceneUpdateTopicSettings(visible=True)},
        camera_state=fl.ThreeDeeCameraState(distance=6.5, perspective=False, phi=0.0, theta_offset=90.0,
                                            target=(0.0, 0.0, 0.0))))
    camera = fl.ImagePanel(title="camera", config=fl.ImageConfig(image_mode=fl.ImageModeConfig(
        image_topic=IMAGE, calibration_topic=CALIBRATION)))
    events = fl.LogPanel(title="supervisor events", config=fl.LogConfig(topic_to_render=LOG))
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=3, content=pool), fl.SplitItem(proportion=1, content=events)])),
        fl.SplitItem(proportion=2, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(content=camera),
            fl.SplitItem(content=plot("omega", "commanded ω (Hz)")),
            fl.SplitItem(content=plot("offset", "commanded b (rad)"))])),
    ]))


class Sink(Protocol):
    def wants(self, topic: str) -> bool: ...
    def write_record(self, spec: ChannelSpec, data: bytes, log_time: int) -> None: ...


class LiveServer:
    """The Foxglove WebSocket server of a run (loopback by default): every Foxglove channel, advertised
    when the server starts."""

    def __init__(self, topics: list[str], host: str = "127.0.0.1", port: int = DEFAULT_PORT):
        self.context = foxglove.Context()
        self.channels = {t: self._channel(channel_spec(t)) for t in topics}
        try:
            self.server = foxglove.start_server(name="sharkswarm", host=host, port=port, context=self.context)
        except RuntimeError as err:  # FoxgloveError: the address is taken or not this machine's
            for channel in self.channels.values():
                channel.close()
            raise OSError(f"--foxglove {host}:{port}: {err}") from None
        self.host, self.port = host, self.server.port

    def _channel(self, spec: ChannelSpec) -> foxglove.Channel:
        schema = foxglove.Schema(name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data)
        return foxglove.Channel(spec.topic, schema=schema, message_encoding=spec.message_encoding,
                                context=self.context)

    def wants(self, topic: str) -> bool:
        channel = self.channels.get(topic)
        return channel is not None and channel.has_sinks()

    def write_record(self, spec: ChannelSpec, data: bytes, log_time: int) -> None:
        self.channels[spec.topic].log(data, log_time=log_time)

    def close(self) -> None:
        self.server.stop()
        for channel in self.channels.values():
            channel.close()


def parse_address(text: str) -> tuple[str, int]:
    """HOST:PORT, :PORT, HOST or "" (127.0.0.1:8765) → (host, port); ValueError naming the problem."""
    host, _, port = text.rpartition(":") if ":" in text else (text, "", "")
    host = host.strip("[]") or "127.0.0.1"
    try:
        number = int(port) if port else DEFAULT_PORT
    except ValueError:
        raise ValueError(f"--foxglove: port {port!r} is not a number (give HOST:PORT)") from None
    if not 0 <= number <= 65535:
        raise ValueError(f"--foxglove: port {number} is out of range")
    return host, number


class FoxglovePublisher:
    """Foxglove records of every message and frame put to it, written to its sinks by one worker thread."""

    def __init__(self, view: FoxgloveView, clock: Callable[[], int] = time.time_ns):
        self.view, self.clock = view, clock
        self.sinks: list[Sink] = []
        self.dropped_frames = 0
        self.errors = 0
        self._specs: dict[str, ChannelSpec] = {}
        self._queue: queue.Queue = queue.Queue(QUEUE_SIZE)
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._work, name="foxglove", daemon=True)
        self._thread.start()

    def add_sink(self, sink: Sink) -> None:
        with self._lock:
            self.sinks = [*self.sinks, sink]

    def remove_sink(self, sink: Sink) -> None:
        with self._lock:
            self.sinks = [s for s in self.sinks if s is not sink]

    def put_message(self, msg: schemas.Message) -> None:
        """Enqueue a bus message (a bus callback: returns at once unless the worker is QUEUE_SIZE behind)."""
        self._queue.put((msg, self.clock(), time.monotonic() + DEFER_S))

    def put_frame(self, frame: Frame, *_) -> None:
        """Enqueue a camera frame (the camera loop: returns at once); dropped, and counted, while the worker
        is more than QUEUE_SIZE / 2 behind (camera.mkv keeps every frame)."""
        if self._queue.qsize() > QUEUE_SIZE // 2:
            self.dropped_frames += 1
            return
        self._queue.put((frame, self.clock(), time.monotonic() + DEFER_S))

    def _work(self) -> None:
        # Not niced: a lower-priority thread preempted while it holds the GIL would stall the agents.
        while True:
            item = self._queue.get()
            if item is None:
                return
            what, log_time, due = item
            time.sleep(max(0.0, due - time.monotonic()))  # pacing: each record waits out DEFER_S
            sinks = self.sinks
            try:
                records = self._records(what, log_time, sinks)
                for topic, data in records:
                    spec = self._specs.get(topic) or self._specs.setdefault(topic, channel_spec(topic))
                    for sink in sinks:
                        if sink.wants(topic):
                            sink.write_record(spec, data, log_time)
            except Exception:  # noqa: BLE001 - one bad record must not end the view; counted and logged once
                self.errors += 1
                if self.errors == 1:
                    log.exception("Foxglove view: a record could not be written")

    def _records(self, what, log_time: int, sinks: list[Sink]) -> list[tuple[str, bytes]]:
        if isinstance(what, Frame):
            if not any(s.wants(IMAGE) for s in sinks):
                return []  # nobody records or watches the camera: no JPEG encode
            return self.view.frame(what, log_time)
        if not any(s.wants(t) for s in sinks for t in self.view.topics_of(what)):
            return []  # e.g. the live server alone, no client subscribed: no conversion
        return self.view.message(what, log_time)

    def close(self) -> None:
        """Write what is queued, then stop the worker (the sinks stay open: their owners close them)."""
        self._queue.put(None)
        self._thread.join(timeout=10.0)


if __name__ == "__main__":  # python -m sharkswarm.runtime.record.foxglove > docs/foxglove-layout.json
    from ..config import mock_config

    mock = mock_config(2)
    print(json.dumps(json.loads(layout([r.id for r in mock.team], mock.evader.id).to_json()), indent=1))  # noqa: T201

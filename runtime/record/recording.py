"""The run folder's recordings: every bus message in MCAP, camera frames as lossless video.

    bus.mcap     one channel per bus key, JSON messages with a JSON Schema per type, both derived
                 from comms/schemas.py's message definitions (what replay reads), beside them the Foxglove channels of runtime/record/foxglove.py and its layout
                 (metadata `foxglove.layout`); chunks are closed every FLUSH_PERIOD s, so a killed
                 process loses at most that much and leaves a file `read_messages` reads as it is
                 and `recover` rewrites as a complete MCAP for every other reader.
    camera.mkv   FFV1 gray frames (lossless: replay feeds the tracker the very same pixels)
    frames.csv   frame_index, timestamp_s, episode — one row per recorded frame, flushed each frame
    config.toml  the config used, self-contained: the policy copied in as policy.onnx (its sha256 in
                 policy.onnx.sha256), a learned evader's graph as evader.onnx, the calibration copied in,
                 motion profiles inline; version.txt: the code's

`recording_damage(folder)` says, naming the file, what is missing or broken in a run folder's
recordings (replay --check fails on it); reading a broken message raises RecordingError.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import shutil
import threading
import time
from pathlib import Path
from typing import Callable, Iterator

import cv2
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import CompressionType, Writer

from sharkswarm.comms import schemas
from sharkswarm.comms.bus import Bus
from sharkswarm.models.shipped import SHIPPED_EVADER
from sharkswarm.vision import Frame, FrameSourceError
from sharkswarm.version import code_version
from sharkswarm.vision.frames import to_gray

from ..config import RuntimeConfig
from ..nodes import progress

FLUSH_PERIOD = 0.5  # s between MCAP chunk flushes
CHUNK_SIZE = 256 * 1024
LAYOUT_METADATA = "foxglove.layout"
UNFINISHED_SUFFIX = ".unfinished"  # a killed run's cut recording, kept by recover()
BUS_FILE, VIDEO_FILE, FRAMES_FILE = "bus.mcap", "camera.mkv", "frames.csv"
CONFIG_FILE, VERSION_FILE, SUMMARY_FILE = "config.toml", "version.txt", "summary.json"
POLICY_FILE, EVADER_FILE, CALIBRATION_STEM = "policy.onnx", "evader.onnx", "calibration"
POLICY_SHA_FILE = POLICY_FILE + ".sha256"
TYPES = {cls.__name__: cls for cls in schemas.MESSAGES.values()}


class RecordingError(ValueError):
    """A run folder's file that cannot be used; the message names it."""


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_run_info(out: Path, config: RuntimeConfig, policy_path: Path) -> None:
    """Create a self-contained run folder: the policy (with its sha256) and calibration copied in,
    config.toml naming them by relative paths with motion profiles inline, and version.txt."""
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(policy_path, out / POLICY_FILE)
    (out / POLICY_SHA_FILE).write_text(f"{sha256(out / POLICY_FILE)}  {POLICY_FILE}\n")
    camera = config.camera
    if camera.calibration:
        source = config.path(camera.calibration)
        shutil.copyfile(source, out / (CALIBRATION_STEM + source.suffix))
        camera = dataclasses.replace(camera, calibration=CALIBRATION_STEM + source.suffix)
    if not (camera.source.isdigit() or "://" in camera.source or camera.source == "mock"):
        camera = dataclasses.replace(camera, source=str(Path(config.camera_spec()).resolve()))  # an input, not copied
    robots = tuple(dataclasses.replace(r, profile=r.motion_profile(config.base_dir).to_dict()) if r.profile else r
                   for r in config.robots)
    evader = config.policy.evader
    if evader.startswith("learned"):  # the evader's graph too (the shipped one or a file)
        kind, _, evader_file = config.evader_policy().partition(":")
        shutil.copyfile(Path(evader_file) if evader_file else SHIPPED_EVADER, out / EVADER_FILE)
        evader = f"learned:{EVADER_FILE}"
    used = dataclasses.replace(config, policy=dataclasses.replace(config.policy, pursuer=POLICY_FILE, evader=evader),
                               camera=camera, robots=robots)
    (out / CONFIG_FILE).write_text(used.to_toml())
    (out / VERSION_FILE).write_text(code_version() + "\n")


def check_policy(folder: Path) -> None:
    """RecordingError if the run's policy.onnx is not the one recorded (its sha256 differs)."""
    sha_file = folder / POLICY_SHA_FILE
    if not sha_file.is_file():
        return  # a run folder from before the policy was copied in: its config names the file
    want = sha_file.read_text().split()[0]
    if not (folder / POLICY_FILE).is_file():
        raise RecordingError(f"{folder / POLICY_FILE}: missing (the run's policy)")
    got = sha256(folder / POLICY_FILE)
    if got != want:
        raise RecordingError(f"{folder / POLICY_FILE}: sha256 {got[:12]}… differs from the recorded "
                             f"{want[:12]}… ({POLICY_SHA_FILE}): not the policy of this run")


def _start_writer(stream, library: str = "sharkswarm-runtime") -> Writer:
    writer = Writer(stream, compression=CompressionType.NONE, chunk_size=CHUNK_SIZE)
    writer.start(profile="", library=library)
    return writer


def subscribe_pool(bus: Bus, callback: Callable[[schemas.Message], None]) -> None:
    """`callback` for every Tracks, Command, RobotTelemetry and Event of the bus's pool."""
    keys = bus.keys
    for key, cls in ((keys.tracks, schemas.Tracks), (keys.command(), schemas.Command),
                     (keys.telemetry(), schemas.RobotTelemetry), (keys.events, schemas.Event)):
        bus.subscribe(key, cls, callback)


class BusRecorder:
    """Subscribes to every key of a pool and writes each message to an MCAP file."""

    def __init__(self, bus: Bus, path: str | Path):
        self.bus, self.path = bus, Path(path)
        self._stream = open(self.path, "wb")
        self._writer = _start_writer(self._stream)
        self._schemas = {name: self._writer.register_schema(f"sharkswarm.{name}", "jsonschema",
                                                            json.dumps(schemas.json_schema(cls)).encode())
                         for name, cls in TYPES.items()}
        self._channels: dict[str, int] = {}
        self._lock = threading.Lock()
        self._last_flush = time.monotonic()
        self._closed = False
        self.count = 0
        self.tracks_stamp: float | None = None  # of the latest Tracks written
        self.command_stamp: dict[int, float] = {}  # robot → stamp of its latest command written
        self.last_event: schemas.Event | None = None  # the latest Event written
        self._foxglove_channels: dict[str, int] = {}
        self.on_message: Callable[[schemas.Message], None] | None = None  # after each write: the Foxglove view
        subscribe_pool(bus, self.write)
        self.topic_root = bus.keys.root

    def write(self, msg: schemas.Message) -> None:
        name = type(msg).__name__
        topic = {"Tracks": "tracks", "Event": "events"}.get(name) or \
            f"robots/{msg.robot_id}/{'command' if name == 'Command' else 'telemetry'}"
        now = time.time_ns()
        with self._lock:
            if self._closed:
                return
            channel = self._channels.get(topic)
            if channel is None:
                channel = self._channels[topic] = self._writer.register_channel(
                    f"{self.topic_root}/{topic}", "json", self._schemas[name], {"key": topic})
            self._add(channel, now, json.dumps(schemas.to_dict(msg)).encode(), int(msg.stamp * 1e9))
            if name == "Tracks":
                self.tracks_stamp = msg.stamp
            elif name == "Command":
                self.command_stamp[msg.robot_id] = msg.stamp
            elif name == "Event":
                self.last_event = msg
        progress.notify()
        if self.on_message is not None:
            self.on_message(msg)

    # ---- the Foxglove channels (runtime/record/foxglove.py's sink) ---------------------------
    def wants(self, topic: str) -> bool:
        return True

    def write_layout(self, layout_json: str) -> None:
        """Store a Foxglove layout in the file (metadata `foxglove.layout`): Foxglove opens the recording with it."""
        with self._lock:
            self._writer.add_metadata(LAYOUT_METADATA, {"": layout_json})

    def write_record(self, spec, data: bytes, log_time: int) -> None:
        """One message of a Foxglove channel (a foxglove.ChannelSpec), beside the project's own."""
        with self._lock:
            if self._closed:
                return
            channel = self._foxglove_channels.get(spec.topic)
            if channel is None:
                schema = self._writer.register_schema(spec.schema_name, spec.schema_encoding, spec.schema_data)
                channel = self._foxglove_channels[spec.topic] = self._writer.register_channel(
                    spec.topic, spec.message_encoding, schema, {"view": "foxglove"})
            self._add(channel, log_time, data, log_time)

    def _add(self, channel: int, log_time: int, data: bytes, publish_time: int) -> None:
        self._writer.add_message(channel, log_time, data, publish_time, self.count)
        self.count += 1
        if time.monotonic() - self._last_flush > FLUSH_PERIOD:
            self._writer.flush()
            self._last_flush = time.monotonic()

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self.bus.close()
        with self._lock:
            self._writer.finish()
            self._stream.close()


def is_complete(path: str | Path) -> bool:
    """Whether a recording ends with its summary and footer, so that every MCAP reader opens it."""
    with open(path, "rb") as stream:
        try:
            return make_reader(stream).get_summary() is not None
        except (McapError, EOFError, ValueError, KeyError, AssertionError, OSError):
            return False


def recover(path: str | Path) -> tuple[int, Path] | None:
    """Rewrite a recording cut short by a killed process as a complete MCAP (as `mcap recover` does):
    every message up to the cut, with its schema and channel. The cut file is kept beside it as
    `<name>.unfinished`. Returns (messages, that path), or None when the file was complete."""
    path = Path(path)
    if is_complete(path):
        return None
    cut = path.with_name(path.name + UNFINISHED_SUFFIX)
    path.replace(cut)
    partial = path.with_name(path.name + ".recovering")
    count = 0
    with open(cut, "rb") as source, open(partial, "wb") as target:
        writer = _start_writer(target, library="sharkswarm-runtime (recovered)")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        try:
            for schema, channel, message in NonSeekingReader(source).iter_messages(log_time_order=False):
                if schema is not None and schema.id not in schema_ids:
                    schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
                if channel.id not in channel_ids:
                    channel_ids[channel.id] = writer.register_channel(
                        channel.topic, channel.message_encoding, schema_ids.get(channel.schema_id, 0),
                        channel.metadata)
                writer.add_message(channel_ids[channel.id], message.log_time, message.data, message.publish_time,
                                   message.sequence)
                count += 1
        except Exception:  # noqa: BLE001 - the truncated tail: everything before it is kept
            pass
        writer.finish()
    partial.replace(path)
    return count, cut


def read_messages(path: str | Path) -> Iterator[tuple[str, schemas.Message]]:
    """(topic, message) in recording order; a file cut short by a killed process reads up to the cut."""
    path = Path(path)
    with open(path, "rb") as stream:
        try:
            reader = make_reader(stream)
            records = list(reader.iter_messages(log_time_order=False))
        except (McapError, EOFError, ValueError, KeyError, AssertionError, OSError):
            records = None
        if records is None:
            stream.seek(0)
            records = []
            try:
                for item in NonSeekingReader(stream).iter_messages(log_time_order=False):
                    records.append(item)
            except Exception:  # noqa: BLE001 - the truncated tail of a killed recording
                pass
    for n, (schema, channel, message) in enumerate(records):
        if "key" not in channel.metadata:  # the Foxglove channels have none
            continue
        try:
            yield channel.metadata["key"], schemas.from_dict(TYPES[schema.name.split(".", 1)[1]], json.loads(message.data))
        except (ValueError, KeyError, TypeError, IndexError, AttributeError) as err:
            raise RecordingError(f"{path}: message {n} ({channel.topic}) is damaged: {err}") from None


def mcap_damage(path: str | Path) -> str | None:
    """What is wrong with an MCAP file (missing, not MCAP, cut short, a chunk failing its CRC, a damaged
    message), or None."""
    path = Path(path)
    if not path.is_file():
        return f"{path}: missing"
    with open(path, "rb") as stream:
        try:
            for _ in make_reader(stream, validate_crcs=True).iter_messages(log_time_order=False):
                pass
        except Exception as err:  # noqa: BLE001 - any reader failure is a damaged file
            stream.seek(0)
            count = 0
            try:
                for _ in NonSeekingReader(stream, validate_crcs=True).iter_messages(log_time_order=False):
                    count += 1
            except Exception as inner:  # noqa: BLE001
                if count == 0:
                    return f"{path}: not a readable MCAP file ({inner or err})"
                return f"{path}: cut short or damaged after {count} messages ({inner or err})"
            return f"{path}: no summary or footer (the recording was cut short; {count} messages readable)"
    try:
        for _ in read_messages(path):
            pass
    except RecordingError as err:
        return str(err)
    return None


class FrameRecorder:
    """Lossless gray video of the camera frames plus their timestamps."""

    def __init__(self, folder: str | Path, fps: float, image_size: tuple[int, int]):
        folder = Path(folder)
        self._video = cv2.VideoWriter(str(folder / VIDEO_FILE), cv2.VideoWriter_fourcc(*"FFV1"), fps, image_size,
                                      isColor=False)
        if not self._video.isOpened():
            raise FrameSourceError(f"cannot write {folder / VIDEO_FILE} (FFV1)")
        self._csv_file = open(folder / FRAMES_FILE, "w", newline="")
        self._csv = csv.writer(self._csv_file)
        self._csv.writerow(["frame_index", "timestamp_s", "episode"])
        self.count = 0

    def write(self, frame: Frame, episode: int) -> None:
        self._video.write(to_gray(frame.image))
        self._csv.writerow([frame.index, repr(frame.timestamp), episode])
        self._csv_file.flush()
        self.count += 1

    def close(self) -> None:
        self._video.release()
        self._csv_file.close()


def read_frame_index(folder: str | Path) -> list[tuple[int, float, int]]:
    """(frame_index, timestamp_s, episode) of every recorded frame."""
    with open(Path(folder) / FRAMES_FILE, newline="") as f:
        return [(int(r["frame_index"]), float(r["timestamp_s"]), int(r["episode"])) for r in csv.DictReader(f)]


def read_frames(folder: str | Path) -> Iterator[tuple[Frame, int]]:
    """(frame, episode) of a run folder's recorded video, with the recorded indices and timestamps."""
    folder = Path(folder)
    rows = read_frame_index(folder)
    capture = cv2.VideoCapture(str(folder / VIDEO_FILE))
    if not capture.isOpened():
        raise FrameSourceError(f"cannot open {folder / VIDEO_FILE}")
    try:
        for index, timestamp, episode in rows:
            ok, image = capture.read()
            if not ok:
                return  # the video ends before the CSV (a killed run): recording_damage names it
            yield Frame(index, timestamp, to_gray(image)), episode
    finally:
        capture.release()


def video_frame_count(folder: str | Path) -> int:
    """Frames that camera.mkv actually holds (read through, not the container's claim)."""
    capture = cv2.VideoCapture(str(Path(folder) / VIDEO_FILE))
    try:
        count = 0
        while capture.isOpened() and capture.grab():
            count += 1
        return count
    finally:
        capture.release()


def recording_damage(folder: str | Path) -> list[str]:
    """Everything missing or broken in a run folder's recordings, each naming its file (empty: sound)."""
    folder = Path(folder)
    problems = []
    bus = mcap_damage(folder / BUS_FILE)
    if bus:
        problems.append(bus)
    absent = [f"{folder / name}: missing" for name in (VIDEO_FILE, FRAMES_FILE) if not (folder / name).is_file()]
    if absent:
        return problems + absent
    try:
        rows = read_frame_index(folder)
    except (ValueError, KeyError, TypeError) as err:
        return problems + [f"{folder / FRAMES_FILE}: damaged ({err})"]
    held = video_frame_count(folder)
    if held < len(rows):
        problems.append(f"{folder / VIDEO_FILE}: holds {held} frames, {FRAMES_FILE} lists {len(rows)}: "
                        f"the video is truncated ({len(rows) - held} frames missing)")
    elif held > len(rows):
        problems.append(f"{folder / FRAMES_FILE}: lists {len(rows)} frames, {VIDEO_FILE} holds {held}: "
                        "the frame index disagrees with the video")
    return problems


"""The pool runtime's one TOML configuration, validated with errors that name the field.

`load_config(path)` reads a file, `RuntimeConfig.from_dict(data)` a parsed table, and
`mock_config(n_pursuers)` is the embedded default of `shark-runtime run --mock`. Every
section is a frozen dataclass below; docs/runtime.md is the reference with an example.
Unknown keys, wrong types, bad values and missing files raise ConfigError naming the
field as `section.key` (robots as `robots[i].key`).
"""

from __future__ import annotations

import dataclasses
import stat
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import tomli_w

from sharkswarm.comms import frame as rf
from sharkswarm.fields import (NonNegativeFloat, NonNegativeInt, PositiveFloat, PositiveInt, Range, Rule, from_table,
                               merge, overrides)
from sharkswarm.comms.bus import BusConfig, KeyChunk
from sharkswarm.models.shipped import SHIPPED_EVADER
from sharkswarm.sim.motion import EVADER_PROFILE, PURSUER_PROFILE, MotionProfile
from sharkswarm.sim.world import MAX_PURSUERS, MIN_PURSUERS, WorldConfig
from sharkswarm.vision.tracker import TrackerConfig

MOCK = "mock"
EVADER_POLICIES = ("heuristic", "random", "learned")  # or "learned:FILE.onnx"
DEFAULT_PROFILES = {"pursuer": PURSUER_PROFILE, "evader": EVADER_PROFILE}
GEOFENCE_MARGIN_M = 0.5  # the geofence lies at most this far beyond the walls
MIN_START_DISTANCE_M = WorldConfig.min_start_distance  # pursuers start at least this far from the evader
MAX_WIRE_OMEGA_HZ = 0xFFFF / rf.OMEGA_SCALE  # what a SET_CPG frame can carry
MAX_WIRE_OFFSET_RAD = 0x7FFF / rf.OFFSET_SCALE
MarkerId = Annotated[int, Range(ge=0, le=49)]  # DICT_4X4_50 markers
# at or above the pursuers' start distance every episode would start captured
CaptureRadius = Annotated[float, Range(gt=0, lt=MIN_START_DISTANCE_M, why="the pursuers start this far from the evader")]
WireOmega = Annotated[float, Range(gt=0, le=MAX_WIRE_OMEGA_HZ, why="the RF protocol's range")]
WireOffset = Annotated[float, Range(gt=0, le=MAX_WIRE_OFFSET_RAD, why="the RF protocol's range")]
NODE_CONNECT_TIMEOUT_S = 30.0  # a standalone node waits this long for the router unless bus.connect_timeout


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names the field."""


def _is_evader_policy(text: str) -> bool:
    kind, _, evader_file = text.partition(":")
    return kind in EVADER_POLICIES and (not evader_file or kind == "learned")


EvaderPolicy = Annotated[str, Rule(_is_evader_policy, "heuristic, random, learned or learned:FILE.onnx")]


@dataclass(frozen=True)
class PoolSection:
    name: KeyChunk = "pool"  # bus pool name (a chunk of its keys)
    half_size: PositiveFloat = WorldConfig.half_size  # m: walls at |x| = |y| = half_size
    capture_radius: CaptureRadius = WorldConfig.capture_radius  # m, R_c (the supervisor's, via Team.world)
    horizon_s: PositiveFloat = 30.0  # s: an episode ends here without capture
    dt: PositiveFloat | None = None  # s: control period; None = the model card's
    contact: bool = True  # the mock pool: robots are bodies that cannot overlap (sim/world.py contact)


@dataclass(frozen=True)
class RobotConfig:
    id: MarkerId
    role: Literal["pursuer", "evader"]
    marker: MarkerId | None = None  # ArUco id; None = the robot id
    radio_address: Annotated[int, Range(ge=0, le=rf.MAX_ROBOT_ID)] | None = None  # RF address; None = the robot id
    profile: str | dict = ""  # "" = the role's default, a TOML file, or an inline table
    yaw_offset: float = 0.0  # rad: marker heading → robot heading

    @property
    def address(self) -> int:
        """The robot's RF address (radio_address, or its id)."""
        return self.id if self.radio_address is None else self.radio_address

    def motion_profile(self, base: Path | None = None) -> MotionProfile:
        if isinstance(self.profile, dict):
            return MotionProfile.from_dict(self.profile)
        if not self.profile:
            return DEFAULT_PROFILES[self.role]
        path = Path(self.profile)
        return MotionProfile.from_toml(path if path.is_absolute() or base is None else base / path)


@dataclass(frozen=True)
class CameraSection:
    source: str = MOCK  # "mock", a camera index ("0"), a URL or a video file
    fps: PositiveFloat = 20.0  # mock camera frame rate; for files, their own
    width: PositiveInt = 960
    height: PositiveInt = 540
    calibration: str = ""  # calibration file; "" with the mock camera = its true calibration
    noise_std: NonNegativeFloat = 0.0  # mock camera sensor noise (DN)
    blur_sigma_px: NonNegativeFloat = 0.5


@dataclass(frozen=True)
class PolicySection:
    pursuer: str = ""  # ONNX step graph; "" = the shipped models/policies/pursuer.onnx
    evader: EvaderPolicy = "heuristic"  # learned: the shipped graph


@dataclass(frozen=True)
class RadioSection:
    port: str = MOCK  # "mock" or a serial device / pyserial URL
    repeat_period: PositiveFloat = 0.1  # s between repeats of a robot's command
    failsafe_timeout: PositiveFloat = 1.0  # s: the mock firmware's failsafe
    connect_timeout_s: PositiveFloat = 2.0  # s: a live run refuses to start if the port is not open by then
    telemetry_stale_s: PositiveFloat = 0.5  # s without a reply from a robot → its telemetry is stale
    keys: str = "rf-keys"  # folder of RF key files (`shark-runtime keys init`); a real radio needs it


@dataclass(frozen=True)
class SafetySection:
    stale_track_s: PositiveFloat = 0.3  # stop a robot whose last sighting is older
    camera_timeout_s: PositiveFloat = 0.3  # wall-clock s without any tracks → stop every robot
    geofence_m: float = 2.15  # stop a robot tracked beyond |x| or |y| of this
    max_command_rate_hz: PositiveFloat = 10.0  # per robot; faster commands are dropped
    max_omega_hz: WireOmega | None = None  # None = the robot's profile max_frequency
    max_offset_rad: WireOffset | None = None  # None = the robot's profile max_offset


@dataclass(frozen=True)
class RunSection:
    episodes: PositiveInt = 3
    seed: NonNegativeInt = 0
    realtime: bool = False  # mock: pace to the wall clock
    lockstep_timeout_s: PositiveFloat = 1.0  # mock: wait this long for a tick's commands
    start_timeout_s: PositiveFloat = 10.0  # give up on nodes that never acknowledge an episode's (repeated) START


@dataclass(frozen=True)
class RuntimeConfig:
    robots: tuple[RobotConfig, ...]
    pool: PoolSection = field(default_factory=PoolSection)
    camera: CameraSection = field(default_factory=CameraSection)
    policy: PolicySection = field(default_factory=PolicySection)
    bus: dict = field(default_factory=dict)  # BusConfig fields
    tracker: dict = field(default_factory=dict)  # vision TrackerConfig fields (docs/vision.md)
    radio: RadioSection = field(default_factory=RadioSection)
    safety: SafetySection = field(default_factory=SafetySection)
    run: RunSection = field(default_factory=RunSection)
    base_dir: Path | None = field(default=None, compare=False)  # relative paths resolve here

    # ---- derived --------------------------------------------------------------------
    @property
    def pursuers(self) -> tuple[RobotConfig, ...]:
        return tuple(r for r in self.robots if r.role == "pursuer")

    @property
    def evader(self) -> RobotConfig:
        return next(r for r in self.robots if r.role == "evader")

    @property
    def team(self) -> tuple[RobotConfig, ...]:
        """Robots in world order: pursuers first (by id), the evader last."""
        return self.pursuers + (self.evader,)

    @property
    def is_mock(self) -> bool:
        return self.camera.source == MOCK

    def bus_config(self) -> BusConfig:
        bus = dict(self.bus)
        if bus.get("security_dir"):  # resolved next to the config, like every other path
            bus["security_dir"] = str(self.path(bus["security_dir"]))
        return _build(BusConfig, {"pool": self.pool.name, **bus}, "bus")

    def hub_bus_config(self) -> BusConfig:
        """The bus router (the one-process runtime, or `node supervisor`): listens on bus.listen."""
        return dataclasses.replace(self.bus_config(), mode="router", connect=())

    def node_bus_config(self) -> BusConfig:
        """A standalone node: a client of the router at bus.connect, waiting for it up to bus.connect_timeout."""
        base = self.bus_config()
        if not base.connect:
            raise ConfigError("bus.connect: a standalone node needs the endpoint of the supervisor's router "
                              "(e.g. connect = [\"tcp/127.0.0.1:7447\"])")
        return dataclasses.replace(base, mode="client", listen=(),
                                   connect_timeout=base.connect_timeout or NODE_CONNECT_TIMEOUT_S)

    def camera_spec(self) -> str:
        """camera.source for vision.open_source: an index or URL as is, a file or folder resolved next to the config."""
        source = self.camera.source
        return source if source.isdigit() or "://" in source else str(self.path(source))

    def tracker_config(self) -> TrackerConfig:
        """[tracker] over the tracker's defaults; unless set there, the walls are pool.half_size and the
        tail beat the robots' highest profile max_frequency. ConfigError names the field (tracker.key)."""
        defaults = {"pool_half_size_m": self.pool.half_size,
                    "tail_beat_hz": max(r.motion_profile(self.base_dir).max_frequency for r in self.robots)}
        return _build(TrackerConfig, {**defaults, **self.tracker}, "tracker")

    def radio_url(self) -> str:
        """radio.port for the serial link: a pyserial URL as is, a device path resolved next to the config."""
        return self.radio.port if "://" in self.radio.port else str(self.path(self.radio.port))

    def evader_policy(self) -> str:
        """policy.evader with a learned evader's file resolved against the config's folder."""
        kind, _, evader_file = self.policy.evader.partition(":")
        return f"{kind}:{self.path(evader_file)}" if evader_file else kind

    def path(self, value: str) -> Path:
        p = Path(value)
        return p if p.is_absolute() or self.base_dir is None else self.base_dir / p

    def to_toml(self) -> str:
        data = dataclasses.asdict(self)
        data.pop("base_dir")
        return tomli_w.dumps(_drop_none(data))

    @classmethod
    def from_dict(cls, data: dict, base_dir: Path | None = None) -> "RuntimeConfig":
        config = _build(cls, {**data, "base_dir": base_dir}, "")
        config.validate()
        return config

    def validate(self) -> None:
        """Rules joining several fields, and files (each field's type, range or format is checked on construction)."""
        roles = [r.role for r in self.robots]
        if roles.count("evader") != 1:
            raise ConfigError(f"robots: need exactly one evader, got {roles.count('evader')}")
        n = roles.count("pursuer")
        if not MIN_PURSUERS <= n <= MAX_PURSUERS:
            raise ConfigError(f"robots: need {MIN_PURSUERS}–{MAX_PURSUERS} pursuers, got {n}")
        for what in ("id", "marker", "radio_address"):
            values = [getattr(r, what) if getattr(r, what) is not None else r.id for r in self.robots]
            if len(set(values)) != len(values):
                raise ConfigError(f"robots: {what} values {values} are not unique")
        for i, r in enumerate(self.robots):
            try:
                r.motion_profile(self.base_dir)
            except (ValueError, FileNotFoundError, tomllib.TOMLDecodeError) as err:
                raise ConfigError(f"robots[{i}].profile: {err}") from None
        kind, _, evader_file = self.policy.evader.partition(":")
        if evader_file and not self.path(evader_file).is_file():
            raise ConfigError(f"policy.evader: file not found: {self.path(evader_file)}")
        if kind == "learned" and not evader_file and not SHIPPED_EVADER.is_file():
            raise ConfigError(f"policy.evader: the shipped learned evader {SHIPPED_EVADER} is missing")
        if self.policy.pursuer and not self.path(self.policy.pursuer).is_file():
            raise ConfigError(f"policy.pursuer: file not found: {self.path(self.policy.pursuer)}")
        if self.camera.calibration and not self.path(self.camera.calibration).is_file():
            raise ConfigError(f"camera.calibration: file not found: {self.path(self.camera.calibration)}")
        if not self.is_mock and not self.camera.calibration:
            raise ConfigError("camera.calibration: a real camera needs a calibration file")
        if self.is_mock != (self.radio.port == MOCK):
            raise ConfigError("radio.port: the mock camera and the mock radio go together "
                              f"(camera.source = {self.camera.source!r}, radio.port = {self.radio.port!r})")
        h = self.pool.half_size
        if not h <= self.safety.geofence_m <= h + GEOFENCE_MARGIN_M:
            raise ConfigError(f"safety.geofence_m: {self.safety.geofence_m} m must lie between the walls "
                              f"(pool.half_size = {h} m) and {GEOFENCE_MARGIN_M} m beyond them "
                              "(the tracker holds robots inside the walls: a fence further out never triggers)")
        if "mode" in self.bus or "pool" in self.bus:
            raise ConfigError("bus: the runtime sets mode (the supervisor or one-process run is the router, every "
                              "other node its client) and pool (pool.name); remove bus."
                              + ("mode" if "mode" in self.bus else "pool"))
        self.bus_config()
        self.tracker_config()


def check_devices(config: RuntimeConfig) -> None:
    """ConfigError unless the camera source and radio port a live run opens are there (`check`)."""
    if config.is_mock:
        return
    source = config.camera.source
    if not (source.isdigit() or "://" in source) and not Path(config.camera_spec()).exists():
        raise ConfigError(f"camera.source: {config.camera_spec()} does not exist")
    if "://" not in config.radio.port:
        port = Path(config.radio_url())
        if not port.exists():
            raise ConfigError(f"radio.port: {port} does not exist (is the radio plugged in?)")
        if not stat.S_ISCHR(port.stat().st_mode):
            raise ConfigError(f"radio.port: {port} is not a serial device")


def load_config(path: str | Path, overrides: list[str] = ()) -> RuntimeConfig:
    """Read and validate a pool TOML file, `section.key=value` overrides over it; relative paths in it
    resolve next to it."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: not valid TOML ({err})") from None
    try:
        return RuntimeConfig.from_dict(merge(data, _overrides(overrides)), base_dir=path.parent)
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None


def mock_config(n_pursuers: int = 2, overrides: list[str] = (), **sections) -> RuntimeConfig:
    """The embedded `--mock` configuration: ids 0…N−1 pursuers, N the evader, mock camera and radio;
    `sections` and then the `section.key=value` overrides over it."""
    robots = [{"id": i, "role": "pursuer"} for i in range(n_pursuers)] + [{"id": n_pursuers, "role": "evader"}]
    return RuntimeConfig.from_dict(merge({"robots": robots, **sections}, _overrides(overrides)))


# ---- typed construction -------------------------------------------------------------
def _overrides(items: list[str]) -> dict:
    """Command-line `section.key=value` items as a table (sharkswarm/fields.py), errors as ConfigError."""
    return overrides(items, RuntimeConfig, "", ConfigError)


def _build(cls, data, where: str):
    """A section from its table, keys and types checked (sharkswarm/fields.py), errors as ConfigError."""
    return from_table(cls, data, where, ConfigError, hidden=("base_dir",))


def _drop_none(data):
    if isinstance(data, dict):
        return {k: _drop_none(v) for k, v in data.items() if v is not None}
    if isinstance(data, (list, tuple)):
        return [_drop_none(v) for v in data]
    return data

"""The Zenoh bus: one session per node, key expressions, liveliness.

Keys live under `<prefix>/<pool>/` (default prefix "sharkswarm"):

    tracks                      Tracks, every camera frame
    robots/<id>/command         Command for robot <id>
    robots/<id>/telemetry       RobotTelemetry of robot <id>
    events/<node>               Event (start, capture, stop, E-stop, safety) published by <node>
    nodes/<node>                liveliness token of each node

By default a node is a peer with multicast scouting off, so it talks only to the
endpoints in `listen`/`connect` (loopback in CI). The link lease is short (0.5 s) so a
crashed node's token disappears well under a second after its death on loopback.

Security (docs/comms.md, "Securing the bus"): whenever an endpoint is not loopback (or
`secure = true`), every link is TLS with mutual authentication by the pool's certificates
(`security_dir`, made by `shark-runtime secure init`) and a router enforces the access
control generated with them (comms/bus_security.py): a node may publish only its own keys.
The ACL sees keys, never payloads, so a subscriber checks that they agree: a command or
telemetry whose payload names another robot than its key is dropped (reason "key"), and a
received Event's `source` is the node named by its key.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import re
import threading
from dataclasses import dataclass
from typing import Annotated, Callable, Literal

import zenoh

from .. import fields
from ..fields import Rule, from_table
from . import schemas
from .bus_security import load_access_control, tls_config

log = logging.getLogger(__name__)


ENDPOINT = re.compile(r"^(tcp|udp|tls|quic)/(\[[0-9a-fA-F:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})(#.*)?$")


class BusError(ValueError):
    """The bus cannot be joined (bad endpoint, port in use, nothing listening); the message names the endpoints."""


def _is_endpoint(text: str) -> bool:
    """Whether `text` is `proto/host:port` (tcp, udp, tls, quic; port 0–65535)."""
    m = ENDPOINT.match(text)
    return m is not None and int(m.group(3)) <= 65535


def _is_key_chunk(text: str) -> bool:
    """Whether `text` can be one chunk of a key expression (no wildcard, no leading or trailing /)."""
    return bool(text) and not any(c in text for c in "*$?#") and not text.startswith("/") and not text.endswith("/")


Endpoint = Annotated[str, Rule(_is_endpoint, "proto/host:port (e.g. 'tcp/127.0.0.1:7447'; proto tcp, udp, tls "
                                            "or quic; port 0–65535)")]
KeyChunk = Annotated[str, Rule(_is_key_chunk, "a plain key expression chunk (not empty, no * $ ? #, no leading or "
                                             "trailing /)")]


@dataclass(frozen=True)
class BusConfig:
    """Where and how a node joins the bus."""

    pool: KeyChunk = "pool"
    prefix: KeyChunk = "sharkswarm"
    mode: Literal["peer", "client", "router"] = "peer"
    listen: tuple[Endpoint, ...] = ()  # e.g. ("tcp/127.0.0.1:7447",)
    connect: tuple[Endpoint, ...] = ()
    multicast_scouting: bool = False
    lease: float = 0.5  # s: a silent link is declared dead after this
    keep_alive: int = 4  # keep-alive messages per lease
    connect_timeout: float = 0.0  # s a client keeps retrying its connect endpoints at start (0: fail at once)
    # Zenoh's low-latency unicast transport: no batching pipeline and no QoS priorities,
    # messages up to one batch (64 KB). Negotiated per link (a mixed pair still talks); it
    # lowers the loopback p99 when both ends use it (docs/benchmarks.md, "Comms").
    low_latency: bool = True
    # TLS + mutual authentication + (router) access control; None: on when any endpoint is not loopback.
    secure: bool | None = None
    security_dir: str = ""  # ca.pem, <node>.pem/.key and acl.json from `shark-runtime secure init`

    def __post_init__(self) -> None:
        fields.check(self, "bus")
        if self.mode == "client" and not self.connect:
            raise ValueError("bus mode client needs a connect endpoint (the router's)")
        if self.is_secure:
            bad = [e for e in self.listen + self.connect if e.split("/", 1)[0] not in ("tcp", "tls")]
            if bad:
                raise ValueError(f"secured bus: endpoints must be tcp/ or tls/ (they run as tls/), got {bad}")
            if not self.security_dir:
                raise ValueError("secured bus (an endpoint is not loopback): set bus.security_dir to the folder "
                                 "of `shark-runtime secure init`, or secure = false to run it in the clear")

    @property
    def is_secure(self) -> bool:
        """TLS + access control: `secure` if set, else whether any endpoint is not loopback."""
        if self.secure is not None:
            return self.secure
        return any(not _is_loopback(e) for e in self.listen + self.connect)

    def endpoints(self, which: tuple[str, ...]) -> list[str]:
        """`which` as this node opens them: tcp/ becomes tls/ on a secured bus."""
        return [("tls/" + e.split("/", 1)[1]) if self.is_secure else e for e in which]

    @classmethod
    def from_dict(cls, data: dict) -> "BusConfig":
        return from_table(cls, data, "bus")

    def zenoh_config(self, node: str = "") -> zenoh.Config:
        """The Zenoh session config of `node` (its name picks its certificate on a secured bus)."""
        c = zenoh.Config()
        c.insert_json5("mode", json.dumps(self.mode))
        c.insert_json5("listen/endpoints", json.dumps(self.endpoints(self.listen)))
        c.insert_json5("connect/endpoints", json.dumps(self.endpoints(self.connect)))
        if self.connect_timeout > 0:
            c.insert_json5("connect/timeout_ms", json.dumps(round(self.connect_timeout * 1000)))
            c.insert_json5("connect/retry", json.dumps({"period_init_ms": 100, "period_max_ms": 500,
                                                        "period_increase_factor": 2}))
        if self.is_secure:
            c.insert_json5("transport/link/protocols", json.dumps(["tls"]))
            c.insert_json5("transport/link/tls", json.dumps(tls_config(self.security_dir, node)))
            if self.mode == "router":
                c.insert_json5("access_control", json.dumps(load_access_control(self.security_dir)))
        c.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        c.insert_json5("transport/link/tx/lease", json.dumps(round(self.lease * 1000)))
        c.insert_json5("transport/link/tx/keep_alive", json.dumps(self.keep_alive))
        c.insert_json5("transport/unicast/lowlatency", json.dumps(self.low_latency))
        c.insert_json5("transport/unicast/qos/enabled", json.dumps(not self.low_latency))
        return c


def _is_loopback(endpoint: str) -> bool:
    host = endpoint.split("/", 1)[-1].rsplit(":", 1)[0].strip("[]").split("#")[0]
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: assume it is reached over the network


@dataclass(frozen=True)
class Keys:
    """Key expressions of one pool."""

    root: str  # "<prefix>/<pool>"

    @classmethod
    def of(cls, config: BusConfig) -> "Keys":
        return cls(f"{config.prefix}/{config.pool}")

    @property
    def tracks(self) -> str:
        return f"{self.root}/tracks"

    @property
    def events(self) -> str:
        """Every node's events (subscribe here); a node publishes on event_source(its name)."""
        return f"{self.root}/events/**"

    def event_source(self, node: str) -> str:
        return f"{self.root}/events/{node}"

    def source_of_event(self, key: str) -> str:
        """The publishing node named by an event's key ("unknown" for a key without one)."""
        prefix = f"{self.root}/events/"
        return key[len(prefix):] if key.startswith(prefix) and "/" not in key[len(prefix):] else "unknown"

    def command(self, robot_id: int | str = "*") -> str:
        return f"{self.root}/robots/{robot_id}/command"

    def telemetry(self, robot_id: int | str = "*") -> str:
        return f"{self.root}/robots/{robot_id}/telemetry"

    def robot_of(self, key: str) -> int | None:
        """The robot a command or telemetry key names (None for a key without one)."""
        prefix = f"{self.root}/robots/"
        rest = key[len(prefix):].split("/") if key.startswith(prefix) else []
        return int(rest[0]) if len(rest) == 2 and rest[0].isdigit() else None

    def node(self, name: str = "*") -> str:
        return f"{self.root}/nodes/{name}"


class Bus:
    """A node's Zenoh session: publishes and subscribes schema messages, holds its liveliness token.

    Use as a context manager or call close(); close() undeclares everything and never hangs.
    """

    def __init__(self, config: BusConfig, node: str):
        self.config, self.node = config, node
        self.keys = Keys.of(config)
        try:
            self.session = zenoh.open(config.zenoh_config(node))
        except zenoh.ZError as err:
            raise BusError(f"node {node!r} cannot join the bus as a {config.mode} (listen {list(config.listen)}, "
                           f"connect {list(config.connect)}): {str(err).split(' at /')[0]}") from None
        self._closed = False
        self._lock = threading.Lock()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._subscribers: list = []
        self.receivers: list[schemas.Receiver] = []
        self._token = self.session.liveliness().declare_token(self.keys.node(node))

    # ---- publishing -----------------------------------------------------------------
    def publish(self, msg: schemas.Message) -> None:
        """Publish `msg` on its key (commands and telemetry on their robot's key)."""
        if isinstance(msg, schemas.Tracks):
            key = self.keys.tracks
        elif isinstance(msg, schemas.Command):
            key = self.keys.command(msg.robot_id)
        elif isinstance(msg, schemas.RobotTelemetry):
            key = self.keys.telemetry(msg.robot_id)
        elif isinstance(msg, schemas.Event):
            key = self.keys.event_source(self.node)
        else:
            raise TypeError(f"not a bus message: {msg!r}")
        # Commands and events must not be lost (a stall would drop them from the recording);
        # tracks and telemetry are superseded by the next one, so they may be dropped under load.
        self.put(key, schemas.encode(msg), lossless=isinstance(msg, (schemas.Command, schemas.Event)))

    def put(self, key: str, payload: bytes, lossless: bool = False) -> None:
        """Publish raw bytes on `key` (declared publishers are reused).

        lossless: block when the transmit queue is full instead of dropping the message.
        A closed bus drops it: callbacks on Zenoh's threads may still publish while a node closes.
        The put holds the lock so that close() never undeclares a publisher in use (zenoh-python
        refuses that with "Already borrowed").
        """
        with self._lock:
            if self._closed:
                log.debug("bus of %s is closed: not publishing on %s", self.node, key)
                return
            pub = self._publishers.get(key)
            if pub is None:
                congestion = zenoh.CongestionControl.BLOCK if lossless else zenoh.CongestionControl.DROP
                pub = self._publishers[key] = self.session.declare_publisher(
                    key, congestion_control=congestion, express=True)
            pub.put(payload)

    # ---- subscribing ----------------------------------------------------------------
    def subscribe(self, key: str, expected: type, callback: Callable[[schemas.Message], None]) -> schemas.Receiver:
        """Call `callback(msg)` for every valid `expected` message on `key` (a command or telemetry only if
        its payload names the robot its key does); returns the Receiver whose `dropped` counts the rejected
        payloads. Callbacks run on Zenoh's threads."""
        receiver = schemas.Receiver(expected, callback)
        if expected is schemas.Event:
            receiver.source_of = self.keys.source_of_event
        elif expected in (schemas.Command, schemas.RobotTelemetry):
            receiver.robot_of = self.keys.robot_of
        self._subscribers.append(self.session.declare_subscriber(
            key, lambda sample: receiver(sample.payload.to_bytes(), str(sample.key_expr))))
        self.receivers.append(receiver)
        return receiver

    def on_tracks(self, callback) -> schemas.Receiver:
        return self.subscribe(self.keys.tracks, schemas.Tracks, callback)

    def on_command(self, callback, robot_id: int | str = "*") -> schemas.Receiver:
        return self.subscribe(self.keys.command(robot_id), schemas.Command, callback)

    def on_telemetry(self, callback, robot_id: int | str = "*") -> schemas.Receiver:
        return self.subscribe(self.keys.telemetry(robot_id), schemas.RobotTelemetry, callback)

    def on_events(self, callback) -> schemas.Receiver:
        return self.subscribe(self.keys.events, schemas.Event, callback)

    def watch_nodes(self, on_join: Callable[[str], None], on_leave: Callable[[str], None]) -> None:
        """Call on_join(name) for every node alive now or later, on_leave(name) when one goes or dies."""
        prefix = self.keys.node("")

        def handle(sample: zenoh.Sample) -> None:
            name = str(sample.key_expr)[len(prefix):]
            (on_join if sample.kind == zenoh.SampleKind.PUT else on_leave)(name)
        self._subscribers.append(self.session.liveliness().declare_subscriber(self.keys.node(), handle, history=True))

    # ---- lifecycle ------------------------------------------------------------------
    def close(self) -> None:
        """Undeclare the token, publishers and subscribers and close the session (idempotent)."""
        with self._lock:  # waits for a put in progress; later puts see _closed
            if self._closed:
                return
            self._closed = True
        for entity in [self._token, *self._publishers.values(), *self._subscribers]:
            try:
                entity.undeclare()
            except zenoh.ZError as err:  # already gone with a closing session
                log.debug("undeclare: %s", err)
        self.session.close()

    def __enter__(self) -> "Bus":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

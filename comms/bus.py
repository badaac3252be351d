"""The Zenoh bus: one session per node, key expressions, liveliness.

Keys live under `<prefix>/<pool>/` (default prefix "sharkswarm"):

    tracks                      Tracks, every camera frame
    robots/<id>/command         Command for robot <id>
    robots/<id>/telemetry       RobotTelemetry of robot <id>
    events                      Event (start, capture, stop, E-stop, safety)
    nodes/<node>                liveliness token of each node

By default a node is a peer with multicast scouting off, so it talks only to the
endpoints in `listen`/`connect` (loopback in CI). The link lease is short (0.5 s) so a
crashed node's token disappears well under a second after its death on loopback.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import re
import threading
from dataclasses import dataclass
from typing import Callable

import zenoh

from . import schemas

log = logging.getLogger(__name__)


ENDPOINT = re.compile(r"^(tcp|udp|tls|quic)/(\[[0-9a-fA-F:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})(#.*)?$")


class BusError(ValueError):
    """The bus cannot be joined (bad endpoint, port in use, nothing listening); the message names the endpoints."""


def check_endpoint(endpoint: str, where: str = "endpoint") -> None:
    """ValueError unless `endpoint` is `proto/host:port` (tcp, udp, tls, quic; port 0–65535)."""
    m = ENDPOINT.match(endpoint) if isinstance(endpoint, str) else None
    if m is None or int(m.group(3)) > 65535:
        raise ValueError(f"{where} endpoint {endpoint!r} is not proto/host:port "
                         "(e.g. 'tcp/127.0.0.1:7447'; proto tcp, udp, tls or quic; port 0–65535)")


@dataclass(frozen=True)
class BusConfig:
    """Where and how a node joins the bus."""

    pool: str = "pool"
    prefix: str = "sharkswarm"
    mode: str = "peer"  # "peer", "client" or "router"
    listen: tuple[str, ...] = ()  # e.g. ("tcp/127.0.0.1:7447",)
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    lease: float = 0.5  # s: a silent link is declared dead after this
    keep_alive: int = 4  # keep-alive messages per lease
    connect_timeout: float = 0.0  # s a client keeps retrying its connect endpoints at start (0: fail at once)
    # Zenoh's low-latency unicast transport: no batching pipeline and no QoS priorities,
    # messages up to one batch (64 KB). Negotiated per link (a mixed pair still talks); it
    # lowers the loopback p99 when both ends use it (docs/benchmarks.md, "Comms").
    low_latency: bool = True

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "client", "router"):
            raise ValueError(f"bus mode must be peer, client or router, got {self.mode!r}")
        for name in ("pool", "prefix"):
            value = getattr(self, name)
            if not value or any(c in value for c in "*$?#") or value.startswith("/") or value.endswith("/"):
                raise ValueError(f"bus {name} {value!r} is not a plain key expression chunk")
        object.__setattr__(self, "listen", tuple(self.listen))
        object.__setattr__(self, "connect", tuple(self.connect))
        for name in ("listen", "connect"):
            for endpoint in getattr(self, name):
                check_endpoint(endpoint, f"bus {name}")
        if self.mode == "client" and not self.connect:
            raise ValueError("bus mode client needs a connect endpoint (the router's)")

    @classmethod
    def from_dict(cls, data: dict) -> "BusConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        if set(data) - known:
            raise ValueError(f"bus config: unknown field(s) {sorted(set(data) - known)}; known: {sorted(known)}")
        return cls(**data)

    def zenoh_config(self) -> zenoh.Config:
        c = zenoh.Config()
        c.insert_json5("mode", json.dumps(self.mode))
        c.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        c.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        if self.connect_timeout > 0:
            c.insert_json5("connect/timeout_ms", json.dumps(round(self.connect_timeout * 1000)))
            c.insert_json5("connect/retry", json.dumps({"period_init_ms": 100, "period_max_ms": 500,
                                                        "period_increase_factor": 2}))
        c.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        c.insert_json5("transport/link/tx/lease", json.dumps(round(self.lease * 1000)))
        c.insert_json5("transport/link/tx/keep_alive", json.dumps(self.keep_alive))
        c.insert_json5("transport/unicast/lowlatency", json.dumps(self.low_latency))
        c.insert_json5("transport/unicast/qos/enabled", json.dumps(not self.low_latency))
        return c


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
        return f"{self.root}/events"

    def command(self, robot_id: int | str = "*") -> str:
        return f"{self.root}/robots/{robot_id}/command"

    def telemetry(self, robot_id: int | str = "*") -> str:
        return f"{self.root}/robots/{robot_id}/telemetry"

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
            self.session = zenoh.open(config.zenoh_config())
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
            key = self.keys.events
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
        """Call `callback(msg)` for every valid `expected` message on `key`; returns the Receiver
        whose `dropped` counts the rejected payloads. Callbacks run on Zenoh's threads."""
        receiver = schemas.Receiver(expected, callback)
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

"""Every node of a run in one process, each on its own Bus session, joined by a local Zenoh hub.

The hub is a router session listening on the config's `bus.listen` endpoints (a free
loopback port by default); the nodes are its clients, so each has its own liveliness
token and nodes started elsewhere (`shark-runtime node …`) can join through the same
endpoints. `Session.close()` stops everyone's robot first and closes the recorder last.
"""

from __future__ import annotations

import socket
import time
from pathlib import Path

from sharkswarm.comms.bus import Bus, BusConfig
from sharkswarm.comms.serial_link import SerialLink
from sharkswarm.models.onnx_policy import OnnxPolicy

from .agents import make_agents
from .config import RuntimeConfig
from .foxglove import FoxglovePublisher, FoxgloveView, LiveServer
from .nodes import AgentNode, RadioNode, SupervisorNode, TrackerBusNode
from .radio import RadioBridge
from .recording import BUS_FILE, BusRecorder, subscribe_pool
from .supervisor import Supervisor
from .team import Team
from .tracking import TrackerNode


def free_endpoint() -> str:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def hub_and_node_configs(config: RuntimeConfig) -> tuple[BusConfig, BusConfig]:
    """(the hub's router config, the nodes' client config) for a one-process run."""
    base = config.bus_config()
    listen = base.listen or (free_endpoint(),)
    fields = {"pool": base.pool, "prefix": base.prefix, "lease": base.lease, "keep_alive": base.keep_alive}
    return (BusConfig(mode="router", listen=listen, connect=base.connect, **fields),
            BusConfig(mode="client", connect=tuple(e.replace("0.0.0.0", "127.0.0.1") for e in listen), **fields))


class Session:
    """Hub, recorder, tracker, one agent per robot, radio bridge and supervisor on one link."""

    def __init__(self, config: RuntimeConfig, policy: OnnxPolicy, team: Team, link: SerialLink,
                 out: Path | None = None):
        self.config, self.team = config, team
        hub_config, self.node_config = hub_and_node_configs(config)
        self.hub = Bus(hub_config, "runtime")
        self.recorder = BusRecorder(Bus(self.node_config, "recorder"), out / BUS_FILE) if out else None
        self.supervisor = SupervisorNode(Bus(self.node_config, "supervisor"),
                                         Supervisor(config, team, self._publisher("supervisor")))
        self.link = link
        self.radio = RadioNode(Bus(self.node_config, "radio"), RadioBridge(link, config, team, self._publisher("radio")))
        self.tracker = TrackerBusNode(Bus(self.node_config, "tracker"),
                                      TrackerNode.from_config(config))
        self.agents = [AgentNode.open(self.node_config, agent) for agent in make_agents(config, policy, team)]
        self.foxglove: FoxglovePublisher | None = None  # the Foxglove view: recorded with `out`, live if served
        self.live: LiveServer | None = None
        self._foxglove_bus: Bus | None = None
        if self.recorder is not None:
            self._foxglove_view().add_sink(self.recorder)
            self.recorder.write_layout(self.foxglove.view.layout_json)

    def _foxglove_view(self) -> FoxglovePublisher:
        if self.foxglove is None:
            config = self.config
            self.foxglove = FoxglovePublisher(FoxgloveView(self.team, self.tracker.tracker.calibration,
                                                           config.pool.capture_radius, config.pool.half_size))
            if self.recorder is not None:
                self.recorder.on_message = self.foxglove.put_message
            else:
                self._foxglove_bus = Bus(self.node_config, "foxglove")
                subscribe_pool(self._foxglove_bus, self.foxglove.put_message)
            self.tracker.on_published = self.foxglove.put_frame
        return self.foxglove

    def serve_foxglove(self, host: str = "127.0.0.1", port: int = 8765) -> LiveServer:
        """Serve the Foxglove channels live over the Foxglove WebSocket protocol until close()."""
        view = self._foxglove_view()
        self.live = LiveServer(view.view.topics, host, port)
        view.add_sink(self.live)
        return self.live

    def _publisher(self, name: str):
        # Late-bound: the node's Bus exists once its constructor returns.
        return lambda msg: getattr(self, name).bus.publish(msg)

    @property
    def nodes(self) -> list:
        return [self.tracker, *self.agents, self.radio]

    def wait_for_episode(self, episode: int, timeout: float = 10.0) -> None:
        """Block until tracker, agents and radio have reset for `episode` (routes are up)."""
        deadline = time.monotonic() + timeout
        def late():
            return [n.bus.node for n in self.nodes if n.episode != episode and not getattr(n, "closed", False)]
        while late():
            if time.monotonic() > deadline:
                raise TimeoutError(f"nodes {late()} did not start episode {episode} within {timeout} s")
            time.sleep(0.002)

    def drain(self, timeout: float = 2.0) -> bool:
        """Wait until the live agents have handled the last Tracks and the recorder holds it and their commands."""
        if self.recorder is None or self.tracker.last_stamp is None:
            return True
        last, recorder = self.tracker.last_stamp, self.recorder
        def pending():
            return recorder.tracks_stamp != last or any(
                a.tracks_stamp != last or recorder.command_stamp.get(a.agent.robot_id) != a.command_stamp
                for a in self.agents if not a.closed)
        deadline = time.monotonic() + timeout
        while pending():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.005)
        return True

    def close(self) -> None:
        self.drain()
        self.supervisor.supervisor.shutdown()
        for agent in self.agents:
            agent.close()
        self.tracker.close()
        self.supervisor.close()
        time.sleep(0.05)  # let the shutdown STOP reach the recorder
        self.radio.close()
        if self._foxglove_bus is not None:
            self._foxglove_bus.close()
        if self.recorder is not None:
            self.recorder.bus.close()  # no more messages: the Foxglove view writes what it holds, then both close
        if self.foxglove is not None:
            self.foxglove.close()
        if self.live is not None:
            self.live.close()
        if self.recorder is not None:
            self.recorder.close()
        self.link.close()
        self.hub.close()

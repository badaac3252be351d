"""Every node of a run in one process, each on its own Bus session, joined by a local Zenoh hub.

The hub is a router session listening on the config's `bus.listen` endpoints (a free
loopback port by default); the nodes are its clients, so each has its own liveliness
token and nodes started elsewhere (`shark-runtime node …`) can join through the same
endpoints. `Session.close()` stops everyone's robot first and closes the recorder last; a
session that fails while it is built closes what it had opened before the error leaves it.
"""

from __future__ import annotations

import dataclasses
import logging
import socket
import time
from collections import Counter
from pathlib import Path

from sharkswarm.comms.bus import Bus, BusConfig
from sharkswarm.comms.serial_link import SerialLink
from sharkswarm.models.onnx_policy import OnnxPolicy

from ..config import RuntimeConfig
from ..nodes import progress
from ..nodes.adapters import AgentNode, TrackerNode
from ..nodes.agents import make_agents
from ..nodes.team import Team
from ..nodes.tracking import Tracker
from ..record.foxglove import FoxglovePublisher, FoxgloveView, LiveServer
from ..record.recording import BUS_FILE, BusRecorder, subscribe_pool
from .wiring import radio_node, supervisor_node

log = logging.getLogger(__name__)


def free_endpoint() -> str:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def hub_and_node_configs(config: RuntimeConfig) -> tuple[BusConfig, BusConfig]:
    """(the hub's router config, the nodes' client config) for a one-process run."""
    hub = config.hub_bus_config()
    if not hub.listen:
        hub = dataclasses.replace(hub, listen=(free_endpoint(),))
    hub = dataclasses.replace(hub, secure=hub.is_secure)  # the in-process clients are secured as the hub is
    return hub, dataclasses.replace(hub, mode="client", listen=(),
                                    connect=tuple(e.replace("0.0.0.0", "127.0.0.1") for e in hub.listen))


class Session:
    """Hub, recorder, tracker, one agent per robot, radio bridge and supervisor on one link."""

    def __init__(self, config: RuntimeConfig, policy: OnnxPolicy, team: Team, link: SerialLink,
                 out: Path | None = None, clock=time.monotonic):
        """`clock`: the pool's, which times the radio bridge's rate limit and the supervisor's camera watchdog: the
        wall clock, or the mock pool's simulated one."""
        self.config, self.team, self.link = config, team, link
        self.hub = self.recorder = self.supervisor = self.radio = self.tracker = None
        self.agents: list[AgentNode] = []
        self.foxglove: FoxglovePublisher | None = None  # the Foxglove view: recorded with `out`, live if served
        self.live: LiveServer | None = None
        self._foxglove_bus: Bus | None = None
        tracker, agents = Tracker.from_config(config), make_agents(team, policy, config.evader_policy())
        try:
            hub_config, self.node_config = hub_and_node_configs(config)
            self.hub = Bus(hub_config, "runtime")
            self.recorder = BusRecorder(Bus(self.node_config, "recorder"), out / BUS_FILE) if out else None
            self.supervisor = supervisor_node(Bus(self.node_config, "supervisor"), config, team, clock)
            self.radio = radio_node(Bus(self.node_config, "radio"), config, team, link, clock)
            self.tracker = TrackerNode(Bus(self.node_config, "tracker"), tracker)
            for agent in agents:
                self.agents.append(AgentNode.open(self.node_config, agent))
            if self.recorder is not None:
                self._foxglove_view().add_sink(self.recorder)
                self.recorder.write_layout(self.foxglove.view.layout_json)
        except BaseException:
            self.close()
            raise

    def _foxglove_view(self) -> FoxglovePublisher:
        if self.foxglove is None:
            self.foxglove = FoxglovePublisher(FoxgloveView(self.team, self.tracker.tracker.calibration))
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

    @property
    def nodes(self) -> list:
        return [self.tracker, *self.agents, self.radio]

    def rejections(self) -> dict:
        """What the run refused, by reason: RF frames the host dropped, bus payloads every node dropped
        (malformed, or naming another robot than their key), control events the radio bridge ignored (not
        from the supervisor) and READYs the supervisor ignored (not from the node they name). For summary.json."""
        buses = [self.hub, *(n.bus for n in (self.supervisor, self.radio, self.tracker, *self.agents))]
        if self.recorder is not None:
            buses.append(self.recorder.bus)
        bus = sum((r.dropped for b in buses for r in b.receivers), start=Counter())
        ignored = {k: v for k, v in self.radio.bridge.counts.items() if k.startswith("ignored")}
        ignored.update(self.supervisor.supervisor.ignored)
        return {"rf_frames": dict(self.link.rejected), "bus_messages": dict(bus), "control_events_ignored": ignored}

    def start_episode(self, episode: int, seed: int, cancelled=lambda: False) -> bool:
        """Announce `episode` and block until tracker, agents and radio have acknowledged it (the
        supervisor repeats the START meanwhile); False if E-stopped or `cancelled()` first.
        TimeoutError after `run.start_timeout_s`."""
        supervisor = self.supervisor.supervisor
        supervisor.start_episode(episode, seed)
        return supervisor.wait_ready(self.config.run.start_timeout_s, cancelled)

    def drain(self, timeout: float = 2.0) -> bool:
        """Wait until the live agents have handled the last Tracks and the recorder holds it and their commands."""
        if self.recorder is None or self.tracker.last_stamp is None:
            return True
        last, recorder = self.tracker.last_stamp, self.recorder
        def pending():
            return recorder.tracks_stamp != last or any(
                a.tracks_stamp != last or recorder.command_stamp.get(a.agent.robot_id) != a.command_stamp
                for a in self.agents if not a.closed)
        return progress.wait_for(lambda: not pending(), timeout)

    def close(self) -> None:
        """Stop every robot and close every node, the link and the hub (also a half-built session)."""
        if self.tracker is not None:
            self.drain()
        if self.supervisor is not None:
            shutdown = self.supervisor.supervisor.shutdown()
            if self.recorder is not None and not progress.wait_for(lambda: self.recorder.last_event == shutdown, 1.0):
                log.warning("the recorder did not get the shutdown STOP within 1 s")
        for agent in self.agents:
            agent.close()
        for node in (self.tracker, self.supervisor):
            if node is not None:
                node.close()
        if self.radio is not None:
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
        if self.hub is not None:
            self.hub.close()

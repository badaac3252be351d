"""Bus wiring of the nodes: each node is one Bus session (one liveliness token) around its logic.

    tracker     frames → Tracks                       (tracking.TrackerNode)
    agent-<id>  Tracks → Command for robot <id>        (agents.PursuerAgent / EvaderAgent)
    radio       Command → RF; events → STOP/START;     (radio.RadioBridge)
                telemetry → bus
    supervisor  Tracks, liveliness → events            (supervisor.Supervisor)

A node's callbacks run on Zenoh's threads; each node serialises its own with a lock.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

from sharkswarm.comms import schemas
from sharkswarm.comms.bus import Bus
from sharkswarm.vision import FrameSource

from .agents import Agent
from .radio import RadioBridge
from .supervisor import Supervisor, agent_node_name, parse_start
from .tracking import TrackerNode


class Periodic:
    """Call `fn()` every `period` s in a daemon thread until stop()."""

    def __init__(self, period: float, fn: Callable[[], None], name: str):
        self.period, self.fn = period, fn
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self.fn()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


class AgentNode:
    """An agent on the bus: resets on an episode START, publishes its commands."""

    def __init__(self, bus: Bus, agent: Agent):
        self.bus, self.agent = bus, agent
        self.episode: int | None = None  # the latest episode it reset for
        self.closed = False
        self.on_command: Callable[[schemas.Command, float], None] | None = None  # latency probe
        self.tracks_stamp: float | None = None  # of the latest Tracks handled
        self.command_stamp: float | None = None  # of the latest command published
        self._lock = threading.Lock()
        bus.on_events(self._event)
        bus.on_tracks(self._tracks)

    @classmethod
    def open(cls, bus_config, agent: Agent) -> "AgentNode":
        return cls(Bus(bus_config, agent_node_name(agent.robot_id)), agent)

    def _event(self, event: schemas.Event) -> None:
        start = parse_start(event)
        if start is not None:
            with self._lock:
                self.agent.reset(start[1])
                self.episode = start[0]

    def _tracks(self, tracks: schemas.Tracks) -> None:
        with self._lock:
            cmd = self.agent.on_tracks(tracks)
        if cmd is not None:
            if self.on_command is not None:
                self.on_command(cmd, time.perf_counter())
            self.bus.publish(cmd)
            self.command_stamp = cmd.stamp
        self.tracks_stamp = tracks.stamp

    def close(self) -> None:
        """Leave the bus (its liveliness token goes: the supervisor stops the robot)."""
        self.closed = True
        self.bus.close()


class RadioNode:
    """The radio bridge on the bus; telemetry published every `telemetry_period` s."""

    def __init__(self, bus: Bus, bridge: RadioBridge, telemetry_period: float = 0.2):
        self.bus, self.bridge = bus, bridge
        self.episode: int | None = None
        bus.on_events(self._event)
        bus.on_command(bridge.on_command)
        self._telemetry = Periodic(telemetry_period, bridge.publish_telemetry, "radio-telemetry")

    def _event(self, event: schemas.Event) -> None:
        self.bridge.on_event(event)
        start = parse_start(event)
        if start is not None:
            self.episode = start[0]

    def close(self) -> None:
        self._telemetry.stop()
        self.bridge.stop(reason="shutdown")
        self.bus.close()


class SupervisorNode:
    """The supervisor on the bus, with its camera watchdog thread."""

    def __init__(self, bus: Bus, supervisor: Supervisor, watchdog_period: float = 0.02):
        self.bus, self.supervisor = bus, supervisor
        bus.on_tracks(supervisor.on_tracks)
        bus.watch_nodes(supervisor.on_node_join, supervisor.on_node_leave)
        self._watchdog = Periodic(watchdog_period, supervisor.watchdog, "supervisor-watchdog")

    def close(self) -> None:
        self._watchdog.stop()
        self.bus.close()


class TrackerBusNode:
    """The tracker on the bus: publishes one Tracks per frame; resets on an episode START."""

    def __init__(self, bus: Bus, tracker: TrackerNode):
        self.bus, self.tracker = bus, tracker
        self.episode: int | None = None
        self.frames = 0
        self.last_stamp: float | None = None  # of the latest Tracks published
        self.on_tracks: Callable[[schemas.Tracks, float], None] | None = None  # (tracks, capture time): status
        self.on_published: Callable[[object, schemas.Tracks], None] | None = None  # (frame, tracks): Foxglove
        self._lock = threading.Lock()
        bus.on_events(self._event)

    def _event(self, event: schemas.Event) -> None:
        start = parse_start(event)
        if start is not None:
            with self._lock:
                self.tracker.reset()
                self.episode = start[0]

    def process(self, frame, captured: float | None = None) -> schemas.Tracks:
        """Track and publish one frame; `captured`: its perf_counter capture time (default: now)."""
        captured = time.perf_counter() if captured is None else captured
        with self._lock:
            tracks = self.tracker.process(frame)
        self.frames += 1
        if self.on_tracks is not None:  # before publishing: the hook sees the tracks before any command
            self.on_tracks(tracks, captured)
        self.bus.publish(tracks)
        self.last_stamp = tracks.stamp
        if self.on_published is not None:
            self.on_published(frame, tracks)
        return tracks

    def run(self, source: FrameSource, stop: threading.Event,
            on_frame: Callable[[object], None] | None = None) -> None:
        """Track every frame of a live source until it ends or `stop` is set."""
        while not stop.is_set():
            frame = source.read()
            captured = time.perf_counter()
            if frame is None:
                return
            if on_frame is not None:
                on_frame(frame)
            self.process(frame, captured)

    def close(self) -> None:
        self.bus.close()

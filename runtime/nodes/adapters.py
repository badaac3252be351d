"""Bus adapters: each node is one Bus session (one liveliness token) around its logic.

Names: the logic is a plain class with no bus (it takes and returns messages, or publishes
through a callable); its adapter, here, is `<Logic>Node` and holds it under the logic's name.

    node        adapter          logic                                         what
    tracker     TrackerNode      tracking.Tracker                              frames → Tracks
    agent-<id>  AgentNode        agents.PursuerAgent / EvaderAgent (Agent)     Tracks → Command for robot <id>
    radio       RadioNode        radio.RadioBridge                             Command → RF (only robot K's on
                                                                               robots/K/command); events →
                                                                               STOP/START; telemetry → bus
    supervisor  SupervisorNode   supervisor.Supervisor                         Tracks, liveliness → events

A node's callbacks run on Zenoh's threads; each node serialises its own with a lock.
Tracker, agents and radio reset on the first START of an episode and answer every START
with READY (runtime/nodes/events.py): the supervisor repeats a START until all have answered.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

from sharkswarm.comms import schemas
from sharkswarm.comms.bus import Bus
from sharkswarm.vision import FrameSource

from . import progress
from .agents import Agent
from .events import EpisodeStart, Ready
from .radio import RadioBridge
from .supervisor import Supervisor, agent_node_name
from .tracking import Pacer, Tracker


class EpisodeFollower:
    """A node that resets on an episode's first START and acknowledges every START with READY."""

    bus: Bus
    start: EpisodeStart | None = None  # the episode it last reset for
    _lock: threading.Lock

    @property
    def episode(self) -> int | None:
        return None if self.start is None else self.start.episode

    def follow(self, event: schemas.Event, reset: Callable[[EpisodeStart], None]) -> None:
        start = EpisodeStart.of(event)
        if start is None:
            return
        with self._lock:
            if start != self.start:
                reset(start)
                self.start = start
        self.bus.publish(Ready(self.bus.node, start).event(event.stamp))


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


class AgentNode(EpisodeFollower):
    """An agent on the bus: resets on an episode START, publishes its commands."""

    def __init__(self, bus: Bus, agent: Agent):
        self.bus, self.agent = bus, agent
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
        self.follow(event, lambda start: self.agent.reset(start.seed))

    def _tracks(self, tracks: schemas.Tracks) -> None:
        with self._lock:
            cmd = self.agent.on_tracks(tracks)
        if cmd is not None:
            if self.on_command is not None:
                self.on_command(cmd, time.perf_counter())
            self.bus.publish(cmd)
            self.command_stamp = cmd.stamp
        self.tracks_stamp = tracks.stamp
        progress.notify()

    def close(self) -> None:
        """Leave the bus (its liveliness token goes: the supervisor stops the robot)."""
        self.closed = True
        self.bus.close()


class RadioNode(EpisodeFollower):
    """The radio bridge on the bus; telemetry published every `telemetry_period` s."""

    def __init__(self, bus: Bus, bridge: RadioBridge, telemetry_period: float = 0.2):
        self.bus, self.bridge = bus, bridge
        self._lock = threading.Lock()
        bus.on_events(self._event)
        bus.on_command(bridge.on_command).on_dropped = bridge.refused
        self._telemetry = Periodic(telemetry_period, bridge.publish_telemetry, "radio-telemetry")

    def _event(self, event: schemas.Event) -> None:
        self.bridge.on_event(event)
        self.follow(event, lambda start: None)  # the bridge itself restarts once per episode

    def close(self) -> None:
        self._telemetry.stop()
        self.bridge.stop(reason="shutdown")
        self.bus.close()


class SupervisorNode:
    """The supervisor on the bus, with its camera watchdog thread."""

    def __init__(self, bus: Bus, supervisor: Supervisor, watchdog_period: float = 0.02):
        self.bus, self.supervisor = bus, supervisor
        bus.on_events(supervisor.on_event)
        bus.on_tracks(supervisor.on_tracks)
        bus.watch_nodes(supervisor.on_node_join, supervisor.on_node_leave)
        self._watchdog = Periodic(watchdog_period, supervisor.watchdog, "supervisor-watchdog")

    def close(self) -> None:
        self._watchdog.stop()
        self.bus.close()


class TrackerNode(EpisodeFollower):
    """The tracker (tracking.Tracker) on the bus: publishes one Tracks per frame; resets on an episode START."""

    def __init__(self, bus: Bus, tracker: Tracker):
        self.bus, self.tracker = bus, tracker
        self.frames = 0
        self.last_stamp: float | None = None  # of the latest Tracks published
        self.on_tracks: Callable[[schemas.Tracks, float], None] | None = None  # (tracks, capture time): status
        self.on_published: Callable[[object, schemas.Tracks], None] | None = None  # (frame, tracks): Foxglove
        self._lock = threading.Lock()
        bus.on_events(self._event)

    def _event(self, event: schemas.Event) -> None:
        self.follow(event, lambda start: self.tracker.reset())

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
        """Track every frame of a source, paced to its camera clock, until it ends or `stop` is set."""
        pacer = Pacer()
        while not stop.is_set():
            frame = source.read()
            if frame is None:
                return
            if stop.wait(pacer.delay(frame.timestamp)):
                return
            captured = time.perf_counter()
            if on_frame is not None:
                on_frame(frame)
            self.process(frame, captured)

    def close(self) -> None:
        self.bus.close()

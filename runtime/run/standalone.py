"""`shark-runtime node KIND --config pool.toml`: one node alone, for a run split across computers.

Topology: the supervisor is the bus router, listening on `bus.listen`; every other node
(tracker, radio, one agent per robot) is its client, connecting to `bus.connect` (the
supervisor computer's address; on one machine the same loopback endpoint) and waiting up to
`bus.connect_timeout` for it. Only the endpoints change between one machine and several.

The supervisor runs the episodes: it announces each START and waits (printing whom for)
until every node has answered READY, then ends it on a tracked capture, after
`pool.horizon_s` of camera time, or on E-stop, and starts the next, `run.episodes` in all;
then it stops every robot, waits up to STOP_CONFIRM_S for every robot's telemetry to show it
stopped (saying which did not) and exits; an episode whose tracker leaves the bus (its video
ended) ends then. The tracker tracks its camera paced to the frames' clock. Every node prints
what it does; SIGINT or SIGTERM ends it (the supervisor's first stops every robot, as an
E-stop) and it exits within a second.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from typing import Callable

from sharkswarm.comms import schemas
from sharkswarm.comms.bus import Bus
from sharkswarm.comms.frame import Failsafe
from sharkswarm.comms.schemas import EventKind
from sharkswarm.vision import open_source

from ..config import ConfigError, RuntimeConfig
from ..nodes import progress
from ..nodes.adapters import AgentNode, Periodic, TrackerNode
from ..nodes.agents import PursuerBatch, agent_of
from ..nodes.events import EpisodeStart
from ..nodes.supervisor import Supervisor, agent_node_name
from ..nodes.tracking import Tracker
from .live import open_radio
from .wiring import policy_and_team, radio_node, supervisor_node

log = logging.getLogger(__name__)

KINDS = ("supervisor", "tracker", "agent", "radio")
STATUS_PERIOD_S = 5.0  # between a node's progress lines
WAITING_PERIOD_S = 2.0  # between the supervisor's "waiting for" lines
STOP_CONFIRM_S = 1.0  # at exit: how long the supervisor waits for every robot's telemetry to show it stopped


def run_node(kind: str, config: RuntimeConfig, robot: int | None = None, without_radio: bool = False,
             print_fn: Callable[[str], None] = log.info) -> None:
    """Run one node until SIGINT/SIGTERM (the supervisor: until its episodes are done)."""
    stop = threading.Event()

    def on_signal(*_) -> None:
        stop.set()
        progress.notify()  # wakes the supervisor's episode wait
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    policy, team = policy_and_team(config)
    say = lambda text: print_fn(f"{name}: {text}")  # noqa: E731 - the node's voice
    if kind == "supervisor":
        name = "supervisor"
        hub = config.hub_bus_config()
        if not hub.listen:
            raise ConfigError("bus.listen: the supervisor is the bus router and needs an endpoint to listen on "
                              "(e.g. listen = [\"tcp/0.0.0.0:7447\"])")
        bus = Bus(hub, name)
        say(f"bus router on {list(hub.listen)}, pool {hub.pool!r}; {config.run.episodes} episode(s)")
        node = supervisor_node(bus, config, team)
        stopped = StoppedRobots(bus)
        try:
            _run_episodes(node.supervisor, config, stop, say)
        finally:
            stopped.arm()
            node.supervisor.shutdown()
            missing = stopped.wait(team.ids, STOP_CONFIRM_S)
            say(f"robots {missing}: no telemetry showing them stopped within {STOP_CONFIRM_S} s" if missing else
                "every robot's telemetry shows it stopped")
            node.close()
        return
    bus_config = config.node_bus_config()
    if kind == "agent":
        if robot not in team.ids:
            raise ConfigError(f"--robot: give one of the configured robot ids {list(team.ids)}")
        name = agent_node_name(robot)
        agent = agent_of(team, robot, PursuerBatch(team, policy), config.evader_policy())
        node = AgentNode.open(bus_config, agent)
        role = "evader" if robot == team.evader_id else "pursuer"
        say(f"{role} robot {robot} on {config.policy.evader if role == 'evader' else policy.path.name}; "
            f"client of {list(bus_config.connect)}")
        status_line = lambda: f"{agent.seq} commands, {agent.skipped} ticks skipped"  # noqa: E731
    elif kind == "radio":
        if config.radio.port == "mock":
            raise ConfigError("radio.port: a standalone radio node needs a serial port, not the mock radio")
        name = "radio"
        link = open_radio(config, without_radio)
        try:
            bus = Bus(bus_config, name)
        except BaseException:
            link.close()
            raise
        node = radio_node(bus, config, team, link)
        say(f"serial port {config.radio_url()} {'open' if link.connected else 'NOT OPEN'}; "
            f"client of {list(bus_config.connect)}")
        status_line = lambda: ", ".join(f"{k} {v}" for k, v in sorted(node.bridge.counts.items())) or "no commands"  # noqa: E731
    elif kind == "tracker":
        if config.is_mock:
            raise ConfigError("camera.source: a standalone tracker needs a camera or a video, not the mock camera")
        name = "tracker"
        tracker = Tracker.from_config(config)
        source = open_source(config.camera_spec(), fps=config.camera.fps)
        try:
            node = TrackerNode(Bus(bus_config, name), tracker)
        except BaseException:
            source.close()
            raise
        say(f"camera {config.camera.source}, paced to its clock; client of {list(bus_config.connect)}")
        status_line = lambda: f"{node.frames} frames, camera {node.last_stamp or 0.0:.1f} s"  # noqa: E731

        def track() -> None:
            try:
                node.run(source, stop)
                if not stop.is_set():
                    say(f"camera source ended after {node.frames} frames")
            finally:
                stop.set()
        worker = threading.Thread(target=track, name="tracker", daemon=True)
        worker.start()
    else:
        raise ConfigError(f"node kind must be one of {KINDS}, got {kind!r}")
    node.bus.on_events(lambda e: _report_event(e, say))
    status = Periodic(STATUS_PERIOD_S, lambda: say(status_line()), f"{name}-status")
    say("running; Ctrl-C to stop")
    try:
        stop.wait()
    finally:
        status.stop()
        if kind == "tracker":
            worker.join(timeout=1.0)
            source.close()
        node.close()
        say(f"stopped: {status_line()}")


def _episode_end(supervisor: Supervisor, config: RuntimeConfig, stop: threading.Event) -> str | None:
    """Why the current episode ends now, or None while it runs."""
    if stop.is_set():
        return "E-stop (Ctrl-C)"
    if supervisor.estopped:
        return "E-stop"
    if supervisor.captured:
        return "capture"
    if "tracker" in supervisor.gone:
        return "tracker gone (no more camera time)"
    if supervisor.episode_t0 is not None and supervisor.episode_time >= config.pool.horizon_s - 1e-9:
        return "horizon"
    return None


class StoppedRobots:
    """The robots whose telemetry has shown them not running (failsafe state other than ACTIVE) since `arm()`."""

    def __init__(self, bus: Bus):
        self._stopped: set[int] = set()
        self._armed = False
        bus.on_telemetry(self._telemetry)

    def _telemetry(self, telemetry: schemas.RobotTelemetry) -> None:
        if self._armed and telemetry.failsafe != Failsafe.ACTIVE:
            self._stopped.add(telemetry.robot_id)
            progress.notify()

    def arm(self) -> None:
        self._armed = True

    def wait(self, robots, timeout: float) -> list[int]:
        """Block until every robot of `robots` has shown it stopped or `timeout` s; those that did not."""
        progress.wait_for(lambda: self._stopped >= set(robots), timeout)
        return sorted(set(robots) - self._stopped)


def _report_event(event: schemas.Event, say: Callable[[str], None]) -> None:
    """A node's line for the supervisor's decisions (a START's repeats and READYs are not news)."""
    start = EpisodeStart.of(event)
    if start is not None:
        return
    if event.kind in (EventKind.STOP, EventKind.CAPTURE, EventKind.ESTOP):
        say(f"{event.kind.name}: {event.text}")


def _run_episodes(supervisor: Supervisor, config: RuntimeConfig, stop: threading.Event,
                  say: Callable[[str], None]) -> None:
    """The standalone supervisor's episodes; SIGINT is an E-stop."""
    for k in range(config.run.episodes):
        seed = config.run.seed + k
        supervisor.start_episode(k, seed)
        say(f"episode {k} (seed {seed}): START announced")
        waited = time.monotonic()
        while True:  # the operator may start the other nodes in any order: wait for them, saying for whom
            try:
                ready = supervisor.wait_ready(WAITING_PERIOD_S, cancelled=stop.is_set)
                break
            except TimeoutError:
                say(f"episode {k}: waiting for {supervisor.missing()} ({time.monotonic() - waited:.0f} s)")
        if not ready:
            break
        say(f"episode {k}: every node ready; running")
        while (ended := _episode_end(supervisor, config, stop)) is None:
            progress.wait_for(lambda: _episode_end(supervisor, config, stop) is not None, timeout=None)
        supervisor.finish_episode(ended)  # as the one-process run ends its episodes
        if ended == "capture":
            pursuer, distance, at = supervisor.capture
            say(f"episode {k} (seed {seed}): captured by pursuer {pursuer} at {at:.2f} s ({distance:.3f} m)")
            continue
        say(f"episode {k} (seed {seed}): {ended} at {supervisor.episode_time:.2f} s")
        if ended.startswith("E-stop"):
            break
    if stop.is_set() and not supervisor.estopped:
        supervisor.estop("Ctrl-C")

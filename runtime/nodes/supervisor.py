"""The safety supervisor: decides when robots must stop, and says so on the bus as events.

Reasons a robot is stopped (each added reason is one event; a robot runs again, START,
when its last reason clears): its track is stale (no sighting for `stale_track_s` of
camera time) or lost, it is tracked outside the geofence, its agent's liveliness token
is gone, no tracks at all arrived for `camera_timeout_s` of wall time (frozen camera:
everyone), a capture (everyone, until the next episode), E-stop (everyone, latched) and
shutdown. The radio bridge applies the STOP/START events; `summary()` counts them.

Episodes start with a handshake (runtime/nodes/events.py): `start_episode` announces the START
and the watchdog repeats it every `START_REPEAT_S` until every expected node (tracker,
radio, one agent per robot; a node that was seen and left is not waited for) has answered
READY; `wait_ready` blocks until then, for an E-stop, or for a deadline. A READY counts only
from the node it names (its key events/<node>, which the secured bus lets only that node
use); others are ignored and counted in `ignored`.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections import Counter
from typing import Callable

from sharkswarm.comms import schemas
from sharkswarm.comms.schemas import EventKind

from . import progress
from .events import ALL, EpisodeStart, Ready
from .team import Team, nearest_pursuer

AGENT_PREFIX = "agent-"
START_REPEAT_S = 0.2  # s between repeats of an unacknowledged episode START


def agent_node_name(robot_id: int) -> str:
    return f"{AGENT_PREFIX}{robot_id}"


def expected_nodes(team: Team) -> tuple[str, ...]:
    """The nodes an episode waits for: tracker, radio and one agent per robot."""
    return ("tracker", "radio", *(agent_node_name(i) for i in team.ids))


def tracked_capture(tracks: schemas.Tracks, team: Team) -> tuple[int, float] | None:
    """The capture decision, from the tracks alone: (pursuer id, distance m) of the nearest pursuer if it is
    within the team's capture radius of the evader, else None."""
    gap = nearest_pursuer(tracks, team)
    return gap if gap is not None and gap[1] <= team.world.capture_radius else None


class Supervisor:
    """Watches tracks and node liveliness; publishes STOP/START/CAPTURE/ESTOP events. The one capture
    authority: its CAPTURE event ends an episode (docs/runtime.md, "Safety")."""

    def __init__(self, safety, team: Team, publish: Callable[[schemas.Message], None],
                 wall_clock: Callable[[], float] = time.monotonic, camera_clock: Callable[[], float] | None = None):
        """`safety`: the pool config's [safety] section (config.SafetySection); `wall_clock` times the START
        repeats, `camera_clock` (default: the wall clock) the camera watchdog: the mock pool's simulated
        clock there, so that a loaded machine's stall between two simulated frames is no frozen camera."""
        self.team, self.publish, self.wall_clock = team, publish, wall_clock
        self.camera_clock = camera_clock or wall_clock
        self.safety = safety
        self.reasons: dict[int, set[str]] = {i: set() for i in team.ids}
        self.last_seen: dict[int, float] = {}
        self.stamp = 0.0  # latest camera stamp
        self.handled: float | None = None  # stamp of the latest Tracks fully handled (its events published)
        self.last_tracks_wall: float | None = None
        self.estopped = False
        self.captured = False
        self.capture: tuple[int, float, float] | None = None  # (pursuer, distance m, camera s into the episode)
        self.episode_t0: float | None = None  # camera stamp of the episode's first tracks
        self.shut_down = False
        self.interventions: Counter[str] = Counter()
        self.ignored: Counter[str] = Counter()  # READYs not from the node they name
        self.log: list[schemas.Event] = []
        self.expected = expected_nodes(team)
        self.run_id = secrets.token_hex(4)
        self.start: EpisodeStart | None = None  # the current episode
        self.ready: set[str] = set()  # nodes that acknowledged its START
        self.gone: set[str] = set()  # nodes seen on the bus that left it
        self._last_start_wall = 0.0
        self._ready_changed = threading.Condition(threading.RLock())
        self._lock = self._ready_changed

    # ---- episodes ---------------------------------------------------------------------
    def start_episode(self, episode: int, seed: int) -> None:
        """Clear every reason but E-stop and a gone agent; announce the episode (repeated until READY)."""
        with self._lock:
            for reasons in self.reasons.values():
                reasons.intersection_update({"agent gone"})
            self.last_seen.clear()
            self.captured, self.capture, self.episode_t0 = False, None, None
            self.last_tracks_wall = None
            self.start, self.ready = EpisodeStart(episode, seed, self.run_id), set()
            self._announce()

    def missing(self) -> list[str]:
        """Expected nodes that have not acknowledged the current episode's START."""
        with self._lock:
            return [n for n in self.expected if n not in self.ready and n not in self.gone]

    def wait_ready(self, timeout: float, cancelled: Callable[[], bool] = lambda: False) -> bool:
        """Block until every expected node is READY (True), or E-stop/`cancelled()` (False).

        TimeoutError naming the nodes that did not answer after `timeout` s of repeated STARTs."""
        deadline = time.monotonic() + timeout
        with self._ready_changed:
            while self.missing():
                if self.estopped or cancelled():
                    return False
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"nodes {self.missing()} did not acknowledge the START of episode "
                                       f"{self.start.episode} within {timeout:g} s (repeated every "
                                       f"{START_REPEAT_S} s)")
                self._ready_changed.wait(min(left, 0.05))
            return not self.estopped

    def on_event(self, event: schemas.Event) -> None:
        """Bus events: a node's READY for the current episode, from that node ("" handed over in-process)."""
        ready = Ready.of(event)
        if ready is None:
            return
        if event.source not in (ready.node, ""):
            with self._lock:
                self.ignored[f"READY of {ready.node} (from {event.source})"] += 1
            return
        with self._ready_changed:
            if ready.start == self.start:
                self.ready.add(ready.node)
                self._ready_changed.notify_all()

    def finish_episode(self, ended: str) -> None:
        """End the current episode; `ended` says why ("capture", "horizon", "E-stop (why)", …). A tracked
        capture has stopped every robot already (its CAPTURE event); an E-stop latches first (ESTOP, if
        not yet sent); then every robot is stopped with the event "episode end: <ended>"."""
        if ended == "capture":
            return
        if ended.startswith("E-stop") and not self.estopped:
            self.estop(ended[len("E-stop ("):-1] if ended.startswith("E-stop (") else "episode end")
        with self._lock:
            for reasons in self.reasons.values():
                reasons.add("episode end")
            self._emit(EventKind.STOP, ALL, f"episode end: {ended}")

    @property
    def episode_time(self) -> float:
        """Camera time (s) since the current episode's first tracks (0 before them)."""
        return 0.0 if self.episode_t0 is None else self.stamp - self.episode_t0

    # ---- inputs -----------------------------------------------------------------------
    def on_tracks(self, tracks: schemas.Tracks) -> None:
        with self._lock:
            self.stamp = tracks.stamp
            if self.episode_t0 is None and self.start is not None:
                self.episode_t0 = tracks.stamp
            self.last_tracks_wall = self.camera_clock()
            self._clear_everyone("camera")
            by_id = {p.robot_id: p for p in tracks.robots}
            for i in self.team.ids:
                p = by_id.get(i)
                if p is not None and p.measured:
                    self.last_seen[i] = tracks.stamp
                stale = i in self.last_seen and tracks.stamp - self.last_seen[i] > self.safety.stale_track_s
                self._set(i, "track lost", p is None)
                self._set(i, "stale track", p is not None and stale)
                outside = p is not None and max(abs(p.x), abs(p.y)) > self.safety.geofence_m
                self._set(i, "geofence", outside)
            gap = tracked_capture(tracks, self.team)
            if gap is not None and not self.captured:
                self.captured = True
                self.capture = (gap[0], gap[1], tracks.stamp - self.episode_t0)
                self._emit(EventKind.CAPTURE, gap[0], f"pursuer {gap[0]} within {gap[1]:.3f} m of the evader", "capture")
                for reasons in self.reasons.values():
                    reasons.add("capture")
            self.handled = tracks.stamp
            progress.notify()

    def on_node_join(self, name: str) -> None:
        with self._lock:
            self.gone.discard(name)
            robot = self._robot_of_node(name)
            if robot is not None:
                self._set(robot, "agent gone", False)

    def on_node_leave(self, name: str) -> None:
        with self._ready_changed:
            self.gone.add(name)
            self._ready_changed.notify_all()
            robot = self._robot_of_node(name)
            if robot is not None and not self.shut_down:
                self._set(robot, "agent gone", True)
        progress.notify()

    def watchdog(self) -> None:
        """Call periodically: repeats an unacknowledged START; no tracks for camera_timeout_s of wall
        time → stop everyone."""
        with self._lock:
            if self.start is not None and self.missing() and \
                    self.wall_clock() - self._last_start_wall >= START_REPEAT_S:
                self._announce()
            if self.last_tracks_wall is None:
                return
            silent = self.camera_clock() - self.last_tracks_wall
            if silent > self.safety.camera_timeout_s and not all("camera" in r for r in self.reasons.values()):
                for reasons in self.reasons.values():
                    reasons.add("camera")
                self._emit(EventKind.STOP, ALL, f"camera: no tracks for {silent:.2f} s", "camera silent")

    def estop(self, why: str) -> None:
        with self._lock:
            self.estopped = True
            self._emit(EventKind.ESTOP, ALL, f"E-stop: {why}", "E-stop")
        progress.notify()

    def shutdown(self) -> schemas.Event:
        """Stop every robot for good; the STOP event sent."""
        with self._lock:
            self.shut_down = True
            return self._emit(EventKind.STOP, ALL, "shutdown", "shutdown")

    # ---- report -----------------------------------------------------------------------
    def summary(self) -> dict:
        return {"interventions": dict(self.interventions), "estopped": self.estopped, "ignored": dict(self.ignored)}

    # ---- helpers ----------------------------------------------------------------------
    def _announce(self) -> None:
        self._last_start_wall = self.wall_clock()
        self._emit(EventKind.START, ALL, self.start.event(self.stamp).text)

    def _robot_of_node(self, name: str) -> int | None:
        if name.startswith(AGENT_PREFIX) and name[len(AGENT_PREFIX):].isdigit():
            robot = int(name[len(AGENT_PREFIX):])
            return robot if robot in self.reasons else None
        return None

    def _set(self, robot: int, reason: str, active: bool) -> None:
        reasons = self.reasons[robot]
        if active and reason not in reasons:
            reasons.add(reason)
            self._emit(EventKind.STOP, robot, f"robot {robot}: {reason}", reason)
        elif not active and reason in reasons:
            reasons.discard(reason)
            if not reasons:
                self._emit(EventKind.START, robot, f"robot {robot}: {reason} cleared")

    def _clear_everyone(self, reason: str) -> None:
        if any(reason in r for r in self.reasons.values()):
            for robot in self.team.ids:
                self._set(robot, reason, False)

    def _emit(self, kind: EventKind, robot: int, text: str, reason: str | None = None) -> schemas.Event:
        """Publish an event (returned); `reason` counts it as an intervention."""
        event = schemas.Event(self.stamp, kind, robot, text)
        if reason is not None:
            self.interventions[reason] += 1
        self.log.append(event)
        self.publish(event)
        return event

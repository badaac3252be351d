"""The radio bridge: the rate limit counts forwarded commands on the bridge's clock; telemetry is never stale;
on the secured bus an agent moves only its own robot."""

import shutil
import threading
import time
from types import SimpleNamespace

import pytest

from sharkswarm.comms import schemas
from sharkswarm.comms.bus import Bus, BusConfig
from sharkswarm.comms.bus_security import write_security
from sharkswarm.hil.firmware import SimulatedPool
from sharkswarm.hil.radio import MockRadio
from sharkswarm.comms.schemas import EventKind
from sharkswarm.comms.serial_link import SerialLink
from sharkswarm.runtime.config import mock_config
from sharkswarm.runtime.nodes.events import EpisodeStart
from sharkswarm.runtime.nodes.adapters import RadioNode
from sharkswarm.runtime.nodes.radio import ALL, RadioBridge
from sharkswarm.runtime.run.session import free_endpoint
from sharkswarm.runtime.nodes.team import Team


class _Link:
    def __init__(self):
        self.sent, self.heartbeats, self.telemetry, self.connected = [], [], {}, True
        self.monotonic = _Clock()  # the clock the link stamps telemetry with

    def set_command(self, address, omega, offset):
        if omega > 65.535:
            raise ValueError(f"omega = {omega} outside the wire range [0.0, 65.535]")
        self.sent.append((address, omega, offset))

    def stop(self, address=None):
        pass

    def heartbeat(self, address):
        self.heartbeats.append(address)


class _Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def _bridge(**safety):
    config = mock_config(2, safety=safety)
    link, events, clock = _Link(), [], _Clock()
    return (RadioBridge(link, Team.from_config(config, 0.5), config.safety, events.append, clock=clock), link, events,
            clock)


def test_12_hz_commands_against_a_10_hz_limit_forward_every_other_one():
    bridge, link, events, clock = _bridge(max_command_rate_hz=10.0)
    for k in range(36):
        clock.now = 100.0 + k / 12
        bridge.on_command(schemas.Command(k / 12, 0, k + 1, 1.0 + k / 100, 0.1))
    # a dropped command does not restart the window: 0, 2, 4, … are ≥ 1/10 s after the last forwarded one
    assert [omega for _, omega, _ in link.sent] == [1.0 + k / 100 for k in range(0, 36, 2)]
    assert bridge.counts["forwarded"] == 18 and bridge.counts["dropped (rate limit)"] == 18
    assert [e.kind for e in events] == [EventKind.SAFETY]  # the first drop is reported once


def test_a_future_stamped_command_does_not_block_the_next():
    bridge, link, events, clock = _bridge()
    bridge.on_command(schemas.Command(1e6, 0, 1, 1.0, 0.1))  # a sender's clock far ahead
    clock.now += 0.5
    bridge.on_command(schemas.Command(10.0, 0, 2, 1.5, 0.1))
    assert [omega for _, omega, _ in link.sent] == [1.0, 1.5]


def test_a_new_episodes_first_command_is_not_too_fast_and_repeated_starts_change_nothing():
    bridge, link, events, clock = _bridge()
    bridge.on_command(schemas.Command(10.0, 0, 1, 1.0, 0.1))
    clock.now += 0.05
    bridge.on_command(schemas.Command(10.05, 0, 2, 1.0, 0.1))  # 20 Hz > 10 Hz: dropped
    assert len(link.sent) == 1 and bridge.counts["dropped (rate limit)"] == 1
    start = EpisodeStart(1, 1, "run").event(10.05)
    bridge.on_event(start)
    bridge.on_command(schemas.Command(10.05, 0, 3, 1.0, 0.1))  # the next episode's first command
    assert len(link.sent) == 2
    bridge.on_event(schemas.Event(10.1, EventKind.STOP, 0, "robot 0: stale track"))
    bridge.on_event(start)  # a repeat of the same START does not release robot 0
    assert 0 in bridge.stopped


def test_a_command_written_while_the_port_is_down_is_not_counted_as_forwarded():
    bridge, link, events, clock = _bridge()
    link.connected = False
    bridge.on_command(schemas.Command(10.0, 0, 1, 1.0, 0.1))
    assert bridge.counts["forwarded"] == 0 and bridge.counts["unsent (port down)"] == 1


def test_telemetry_is_published_once_per_reply_and_marks_itself_stale():
    bridge, link, events, clock = _bridge()
    wall = link.monotonic
    reply = SimpleNamespace(omega=1.0, offset=0.0, last_seq=3, failsafe=1, battery=7.4)
    link.telemetry = {a: SimpleNamespace(received=wall.now, telemetry=reply) for a in (0, 1, 2)}
    bridge.publish_telemetry()
    bridge.publish_telemetry()  # nothing new: nothing republished
    assert sum(isinstance(m, schemas.RobotTelemetry) for m in events) == 3
    assert set(link.heartbeats) == {0, 1, 2}  # no robot commanded yet: asked for telemetry
    wall.now += 0.6  # no reply for 0.6 s > radio.telemetry_stale_s = 0.5 s
    bridge.publish_telemetry()
    stale = [e for e in events if isinstance(e, schemas.Event) and "telemetry stale" in e.text]
    assert {e.robot_id for e in stale} == {0, 1, 2} and bridge.stale == {0, 1, 2}
    link.telemetry[0] = SimpleNamespace(received=wall.now, telemetry=reply)
    bridge.publish_telemetry()
    assert bridge.stale == {1, 2} and any("telemetry resumed" in getattr(e, "text", "") for e in events)


def test_everyone_stop_event_holds_every_robot():
    bridge, link, events, clock = _bridge()
    bridge.on_event(schemas.Event(1.0, EventKind.ESTOP, ALL, "E-stop: key"))
    bridge.on_command(schemas.Command(1.0, 0, 1, 1.0, 0.1))
    assert link.sent == [] and bridge.counts["held (stopped)"] == 1


def test_a_command_beyond_the_wire_range_is_counted_not_raised():
    bridge, link, events, clock = _bridge()
    bridge.max_omega[0] = 100.0  # a profile beyond what the RF protocol carries
    bridge.on_command(schemas.Command(1.0, 0, 1, 80.0, 0.1))
    assert link.sent == [] and bridge.counts["rejected (wire range)"] == 1
    assert [e.kind for e in events] == [EventKind.SAFETY] and "wire range" in events[0].text


class Applied:
    """The (robot, ω) of every SET_CPG a firmware applied (its on_command), and waits on them."""

    def __init__(self):
        self.commands: list[tuple[int, float]] = []
        self._changed = threading.Condition()

    def __call__(self, robot, seq, omega, offset):
        with self._changed:
            self.commands.append((robot, omega))
            self._changed.notify_all()

    def wait(self, command, publish, timeout=20.0) -> bool:
        """Publish until `command` is applied; again every 0.05 s, as the routes may not be up yet."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while command not in self.commands and time.monotonic() < deadline:
                publish()
                self._changed.wait(0.05)
            return command in self.commands


@pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")
def test_an_agent_moves_no_other_robot_by_the_key_or_by_the_payload(tmp_path):
    """A secured router, the radio node on the mock radio, and the certificates of agents 0 and 1: agent 1's
    put on robot 0's key is refused by the ACL, its robot-0 payload on its own key by the radio node."""
    nodes = ["runtime", "radio", "supervisor", "agent-0", "agent-1"]
    config = dict(pool="trust", secure=True, security_dir=str(write_security(tmp_path / "pki", "sharkswarm/trust",
                                                                              nodes, [])))
    endpoint = free_endpoint().replace("tcp/", "tls/")
    run_config = mock_config(2)
    team = Team.from_config(run_config, 0.5)
    applied = Applied()
    pool = SimulatedPool(team.world, on_command=applied)
    radio = MockRadio(pool)
    opened = [Bus(BusConfig(mode="router", listen=(endpoint,), **config), "runtime")]

    def node(name):
        opened.append(Bus(BusConfig(mode="client", connect=(endpoint,), **config), name))
        return opened[-1]
    pool.start()
    link = SerialLink(radio.port, pool.keys).start()
    radio_node = None
    try:
        radio_bus = node("radio")
        radio_node = RadioNode(radio_bus, RadioBridge(link, team, run_config.safety, radio_bus.publish))
        bridge, receiver = radio_node.bridge, radio_bus.receivers[-1]
        supervisor, agent0, agent1 = node("supervisor"), node("agent-0"), node("agent-1")
        safety = threading.Event()
        supervisor.on_events(lambda e: e.kind == EventKind.SAFETY and e.source == "radio" and "refused" in e.text
                             and safety.set())
        command = lambda robot, seq, omega: schemas.Command(float(seq), robot, seq, omega, 0.1)  # noqa: E731
        assert applied.wait((1, 1.0), lambda: agent1.publish(command(1, 1, 1.0)))  # the routes are up
        agent1.put(agent1.keys.command(0), schemas.encode(command(0, 2, 2.0)), lossless=True)  # the ACL: denied
        agent1.put(agent1.keys.command(1), schemas.encode(command(0, 3, 2.0)), lossless=True)  # the radio: refused
        # on agent 1's link and key after the forgeries: when it is applied, they have been handled
        assert applied.wait((1, 0.5), lambda: agent1.publish(command(1, 4, 0.5)))
        assert [w for robot, w in applied.commands if robot == 0] == [] and 0 not in bridge.last_stamp
        assert receiver.dropped == {"key": 1} and bridge.counts["refused (key)"] == 1
        assert safety.wait(20.0)  # reported on the bus
        assert applied.wait((0, 1.5), lambda: agent0.publish(command(0, 5, 1.5)))  # robot 0 could move
    finally:
        if radio_node is not None:
            radio_node.close()
        link.close()
        pool.stop()
        radio.close()
        for bus in reversed(opened):
            bus.close()

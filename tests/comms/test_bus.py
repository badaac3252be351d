"""The Zenoh bus on loopback: keys, pub/sub of every schema, bad payloads, liveliness, shutdown."""

import signal
import socket
import subprocess
import sys
import time

import pytest

from sharkswarm.comms import schemas as s
from sharkswarm.comms.bus import Bus, BusConfig, Keys


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def wait_for(condition, timeout=20.0):
    """Poll `condition` until it holds or `timeout` s pass. A condition that publishes (to bring the routes
    up) publishes once per poll, so the poll is slow enough not to flood a loaded machine's queues."""
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.05)
    return condition()


@pytest.fixture
def endpoint():
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture(params=[True, False], ids=["low-latency", "batched"])
def pair(endpoint, request):
    """Two connected nodes, on the low-latency transport (the default) and on Zenoh's batching one."""
    a = Bus(BusConfig(pool="t", listen=(endpoint,), low_latency=request.param), "a")
    b = Bus(BusConfig(pool="t", connect=(endpoint,), low_latency=request.param), "b")
    yield a, b
    b.close()
    a.close()


def test_keys_under_the_prefix():
    keys = Keys.of(BusConfig.from_dict({"pool": "lab", "prefix": "sharkswarm", "connect": ["tcp/127.0.0.1:1"]}))
    assert keys.tracks == "sharkswarm/lab/tracks"
    assert keys.command(3) == "sharkswarm/lab/robots/3/command"
    assert keys.telemetry() == "sharkswarm/lab/robots/*/telemetry"
    assert keys.events == "sharkswarm/lab/events/**" and keys.event_source("supervisor") == "sharkswarm/lab/events/supervisor"
    assert keys.node("tracker") == "sharkswarm/lab/nodes/tracker"


def test_low_latency_transport_is_the_default_and_can_be_switched_off():
    assert BusConfig().zenoh_config().get_json("transport/unicast/lowlatency") == "true"
    assert BusConfig().zenoh_config().get_json("transport/unicast/qos/enabled") == "false"
    batched = BusConfig.from_dict({"low_latency": False}).zenoh_config()
    assert batched.get_json("transport/unicast/lowlatency") == "false"
    assert batched.get_json("transport/unicast/qos/enabled") == "true"


def test_low_latency_and_batched_nodes_still_talk(endpoint):
    a = Bus(BusConfig(listen=(endpoint,), low_latency=True), "a")
    b = Bus(BusConfig(connect=(endpoint,), low_latency=False), "b")
    got = []
    try:
        a.on_tracks(got.append)
        assert wait_for(lambda: (b.publish(s.Tracks(0.0, 1, ())), got)[1], timeout=5.0)
    finally:
        b.close()
        a.close()


@pytest.mark.parametrize("bad", [{"mode": "mesh"}, {"pool": "a/*"}, {"lease_ms": 3}])
def test_bad_config_is_refused(bad):
    with pytest.raises(ValueError):
        BusConfig.from_dict(bad)


@pytest.mark.parametrize("field, value", [
    ("pool", "a/*"), ("prefix", ""), ("mode", "mesh"), ("listen", ["tcp:127.0.0.1"]),
    ("connect", ("tcp/127.0.0.1:99999",)), ("connect", "tcp/127.0.0.1:7447"), ("multicast_scouting", "no"),
    ("lease", "0.5"), ("keep_alive", 4.5), ("connect_timeout", float("nan")), ("low_latency", 1), ("secure", "yes"),
    ("security_dir", None),
])
def test_a_bad_value_of_each_field_is_refused_naming_it(field, value):
    with pytest.raises(ValueError, match=f"^bus.{field}(\\[0\\])?: "):
        BusConfig(**{field: value})
    assert BusConfig(listen=["tcp/127.0.0.1:7447"]).listen == ("tcp/127.0.0.1:7447",)  # an array is a tuple


def test_every_message_crosses_the_bus(pair):
    a, b = pair
    got = []
    a.on_tracks(got.append)
    a.on_command(got.append, robot_id=2)
    a.on_telemetry(got.append)
    a.on_events(got.append)
    sent = [s.Tracks(1.0, 7, (s.RobotPose(0, 0.5, -0.5, 1.0, 0.1, 0.0),)), s.Command(1.0, 2, 9, 1.5, -0.25),
            s.Command(1.0, 3, 9, 1.5, -0.25), s.RobotTelemetry(1.0, 4, 1.5, -0.25, 9, 1, 7.5),
            s.Event(2.0, s.EventKind.CAPTURE, 1, "pursuer 1")]
    warm_ups = [s.Tracks(0.0, 0, ()), s.Command(0.0, 2, 0, 0.0, 0.0), s.RobotTelemetry(0.0, 0, 0.0, 0.0, 0, 0, 0.0),
                s.Event(0.0, s.EventKind.START)]
    assert wait_for(lambda: ([b.publish(m) for m in warm_ups], all(m in got for m in warm_ups))[1])  # routes up
    for msg in sent:
        b.publish(msg)
    expected = [s.decode(s.encode(m)) for m in sent if not (isinstance(m, s.Command) and m.robot_id == 3)]
    arrived = lambda: [m for m in got if m not in warm_ups]  # noqa: E731
    assert wait_for(lambda: len(arrived()) >= len(expected))
    assert [m.source for m in arrived() if isinstance(m, s.Event)] == ["b"]  # the publishing node, from its key
    assert sorted(arrived(), key=repr) == sorted(expected, key=repr)  # no order across keys is promised


def test_bad_payloads_are_counted_and_dropped(pair):
    a, b = pair
    got = []
    rx = a.on_command(got.append)
    good = s.Command(0.0, 1, 1, 1.0, 0.0)
    assert wait_for(lambda: (b.publish(good), got)[1])
    b.put(a.keys.command(1), b"SK\x07\x02")
    b.put(a.keys.command(1), s.encode(s.Event(0.0, s.EventKind.START)))
    b.publish(good)
    assert wait_for(lambda: sum(rx.dropped.values()) == 2 and len(got) >= 2)
    assert rx.dropped == {"version": 1, "kind": 1}


def test_a_command_or_telemetry_naming_another_robot_than_its_key_is_dropped(pair):
    a, b = pair
    commands, telemetry = [], []
    rx = a.on_command(commands.append)
    tx = a.on_telemetry(telemetry.append)
    mine = s.Command(0.0, 1, 1, 1.0, 0.0)
    assert wait_for(lambda: (b.publish(mine), commands)[1])
    # each sent until it is seen: the bus may drop a put on a loaded machine (Zenoh's congestion control)
    forged_command = s.encode(s.Command(0.0, 0, 2, 2.0, 0.3))  # for robot 1's key, robot 0's payload
    forged_telemetry = s.encode(s.RobotTelemetry(0.0, 0, 1.0, 0.0, 3, 1, 7.4))
    assert wait_for(lambda: (b.put(a.keys.command(1), forged_command), rx.dropped)[1])
    assert wait_for(lambda: (b.put(a.keys.telemetry(2), forged_telemetry), tx.dropped)[1])
    assert wait_for(lambda: (b.publish(s.RobotTelemetry(0.0, 2, 1.0, 0.0, 3, 1, 7.4)), telemetry)[1])
    last = s.Command(0.0, 1, 3, 1.0, 0.0)
    assert wait_for(lambda: (b.publish(last), s.decode(s.encode(last)) in commands)[1])
    assert {c.robot_id for c in commands} == {1} and {t.robot_id for t in telemetry} == {2}
    assert set(rx.dropped) == {"key"} and set(tx.dropped) == {"key"}


def test_keys_name_their_robot():
    keys = Keys("sharkswarm/lab")
    assert keys.robot_of(keys.command(3)) == 3 and keys.robot_of(keys.telemetry(12)) == 12
    assert [keys.robot_of(k) for k in (keys.tracks, keys.command("*"), "other/robots/3/command",
                                       "sharkswarm/lab/robots/3/command/x")] == [None] * 4


def test_node_leaving_is_noticed_and_close_does_not_hang(endpoint):
    a = Bus(BusConfig(listen=(endpoint,)), "monitor")
    joined, left = [], []
    a.watch_nodes(joined.append, left.append)
    b = Bus(BusConfig(connect=(endpoint,)), "tracker")
    assert wait_for(lambda: "tracker" in joined)
    b.close()
    b.close()
    assert wait_for(lambda: "tracker" in left)
    a.close()


CRASHER = """
import sys, time
from sharkswarm.comms.bus import Bus, BusConfig
bus = Bus(BusConfig(connect=(sys.argv[1],)), "doomed")
print("up", flush=True)
time.sleep(60)
"""


@pytest.mark.parametrize("death", [signal.SIGKILL, signal.SIGSTOP], ids=["killed", "frozen"])
def test_dead_node_is_noticed_within_a_second(endpoint, death):
    """Killed: its sockets close. Frozen (hung, or a pulled cable): only the 0.5 s link lease finds it."""
    a = Bus(BusConfig(listen=(endpoint,)), "monitor")
    left = {}
    joined = []
    a.watch_nodes(joined.append, lambda name: left.setdefault(name, time.monotonic()))
    proc = subprocess.Popen([sys.executable, "-c", CRASHER, endpoint], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "up"
        assert wait_for(lambda: "doomed" in joined, timeout=10.0)
        killed = time.monotonic()
        proc.send_signal(death)
        assert wait_for(lambda: "doomed" in left, timeout=3.0)
        assert left["doomed"] - killed < 1.0
    finally:
        proc.kill()
        proc.wait()
        a.close()


def test_close_while_other_threads_publish(endpoint):
    """Callbacks may still publish while a node closes: no error, and nothing after the close."""
    import threading

    bus = Bus(BusConfig(listen=(endpoint,)), "busy")
    errors, stop = [], threading.Event()

    def publish_loop(robot):
        k = 0
        while not stop.is_set():
            try:
                bus.publish(s.Command(0.0, robot, k, 1.0, 0.1))
            except Exception as err:  # noqa: BLE001 - the test collects every failure
                errors.append(err)
            k += 1

    threads = [threading.Thread(target=publish_loop, args=(r,)) for r in range(4)]
    for t in threads:
        t.start()
    time.sleep(0.2)
    bus.close()
    stop.set()
    for t in threads:
        t.join(5.0)
    assert errors == []
    bus.publish(s.Command(0.0, 0, 1, 1.0, 0.1))  # dropped, no error

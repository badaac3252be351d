"""The secured bus on real Zenoh sessions over loopback TLS: certificates, mutual TLS, the ACL."""

import json
import shutil

import pytest
import zenoh

from sharkswarm.comms import schemas as s
from sharkswarm.comms.bus import Bus, BusConfig
from sharkswarm.comms.bus_security import publish_rights, write_security

from test_bus import free_port, wait_for  # tests/comms is on sys.path (no __init__.py)

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")
NODES = ["runtime", "tracker", "radio", "supervisor", "agent-0", "agent-1"]


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    root = tmp_path_factory.mktemp("bus")
    return write_security(root / "pool", "sharkswarm/t", NODES, []), write_security(root / "other", "sharkswarm/t",
                                                                                      ["agent-1"], [])


@pytest.fixture
def pool(pki):
    """A secured router on loopback TLS and a node factory: node(name) → its certified client Bus."""
    folder, _ = pki
    endpoint = f"tls/127.0.0.1:{free_port()}"
    config = dict(pool="t", secure=True, security_dir=str(folder))
    opened = [Bus(BusConfig(mode="router", listen=(endpoint,), **config), "runtime")]

    def node(name):
        opened.append(Bus(BusConfig(mode="client", connect=(endpoint,), **config), name))
        return opened[-1]
    yield endpoint, node
    for bus in reversed(opened):
        bus.close()


def raw_client(endpoint, tls):
    c = {"mode": "client", "connect": {"endpoints": [endpoint], "timeout_ms": 1500},
         "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
         "transport": {"link": {"tls": tls}}}
    return zenoh.open(zenoh.Config.from_json5(json.dumps(c)))


def test_a_client_without_the_pools_certificate_cannot_connect(pool, pki):
    endpoint, node = pool
    folder, other = pki
    with pytest.raises(zenoh.ZError):  # TLS, trusts the pool CA, but presents no certificate
        raw_client(endpoint, {"root_ca_certificate": str(folder / "ca.pem")})
    with pytest.raises(zenoh.ZError):  # a certificate from another CA, named like a pool node
        raw_client(endpoint, {"root_ca_certificate": str(folder / "ca.pem"), "connect_certificate":
                              str(other / "agent-1.pem"), "connect_private_key": str(other / "agent-1.key")})
    with pytest.raises(zenoh.ZError):  # plain TCP to the TLS port
        raw_client(endpoint.replace("tls/", "tcp/"), {})


def test_a_certified_agent_cannot_publish_another_robots_command_or_an_estop(pool):
    endpoint, node = pool
    radio, agent1, supervisor = node("radio"), node("agent-1"), node("supervisor")
    commands, events = [], []
    radio.on_command(commands.append)
    radio.on_events(events.append)
    mine = s.decode(s.encode(s.Command(1.0, 1, 1, 1.0, 0.25)))
    assert wait_for(lambda: (agent1.publish(mine), mine in commands)[1])  # legitimate traffic flows
    estop = s.Event(2.0, s.EventKind.ESTOP, -1, "forged")
    agent1.publish(s.Command(2.0, 0, 2, 2.0, 0.3))  # robot 0's command key: denied
    agent1.put(agent1.keys.event_source("supervisor"), s.encode(estop), lossless=True)  # impersonation: denied
    agent1.put(agent1.keys.command(0), s.encode(s.Command(2.0, 0, 3, 2.0, 0.3)))
    agent1.publish(estop)  # allowed on its own key, where it arrives marked as agent-1's (the radio ignores it)
    real = s.Event(3.0, s.EventKind.ESTOP, -1, "operator")
    supervisor.publish(real)
    assert wait_for(lambda: any(e.text == "operator" for e in events))
    assert wait_for(lambda: len(events) == 2, timeout=1.0) and {(e.text, e.source) for e in events} == {
        ("forged", "agent-1"), ("operator", "supervisor")}
    assert [c.robot_id for c in commands] == [1] * len(commands)


def test_the_legitimate_run_is_unaffected(pool):
    endpoint, node = pool
    supervisor, tracker, agent0 = node("supervisor"), node("tracker"), node("agent-0")
    joined, tracks, commands = [], [], []
    supervisor.watch_nodes(joined.append, lambda name: None)
    supervisor.on_tracks(tracks.append)
    supervisor.on_command(commands.append)
    t = s.decode(s.encode(s.Tracks(1.0, 1, (s.RobotPose(0, 0.1, 0.2, 0.0, 0.0, 0.0),))))  # as the wire rounds it
    c = s.Command(1.0, 0, 1, 1.0, 0.0)
    assert wait_for(lambda: (tracker.publish(t), agent0.publish(c), t in tracks and c in commands)[2])
    assert wait_for(lambda: {"tracker", "agent-0"} <= set(joined))  # liveliness crosses the ACL


def test_secured_by_default_when_an_endpoint_is_not_loopback(tmp_path):
    assert not BusConfig(listen=("tcp/127.0.0.1:7447",)).is_secure
    assert not BusConfig(connect=("tcp/localhost:7447", "tcp/[::1]:7447")).is_secure
    with pytest.raises(ValueError, match="security_dir"):
        BusConfig(listen=("tcp/0.0.0.0:7447",))
    cfg = BusConfig(connect=("tcp/192.168.1.10:7447",), security_dir=str(tmp_path))
    assert cfg.is_secure and cfg.endpoints(cfg.connect) == ["tls/192.168.1.10:7447"]
    assert not BusConfig(listen=("tcp/0.0.0.0:7447",), secure=False).is_secure  # the explicit opt-out
    with pytest.raises(ValueError, match="secure init"):
        cfg.zenoh_config("agent-0")  # no certificates in that folder


def test_publish_rights_follow_the_node_roles():
    assert publish_rights("r", "agent-3") == ["r/events/agent-3", "r/robots/3/command"]
    assert publish_rights("r", "tracker") == ["r/events/tracker", "r/tracks"]
    assert publish_rights("r", "radio") == ["r/events/radio", "r/robots/*/telemetry"]
    assert publish_rights("r", "supervisor") == ["r/events/supervisor"]

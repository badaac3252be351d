"""`shark-runtime keys init` / `secure init`, and the radio bridge obeying only the supervisor."""

import logging
import shutil

import pytest
import tomli_w

from sharkswarm.comms import frame as rf
from sharkswarm.comms import schemas
from sharkswarm.comms.schemas import EventKind
from sharkswarm.comms.bus import BusConfig
from sharkswarm.comms.signing import Keyring
from sharkswarm.runtime.shell.cli import main
from sharkswarm.runtime.config import load_config, mock_config
from sharkswarm.runtime.nodes.radio import ALL, RadioBridge
from sharkswarm.runtime.run.live import open_radio_link
from sharkswarm.runtime.nodes.team import Team


class _Link:
    def __init__(self):
        self.stops = []

    def monotonic(self):
        return 0.0

    def stop(self, address=None):
        self.stops.append(address)


def test_radio_bridge_obeys_stop_and_estop_only_from_the_supervisor():
    config = mock_config(2)
    link = _Link()
    bridge = RadioBridge(link, Team.from_config(config, 0.5), config.safety, lambda msg: None)
    bridge.on_event(schemas.Event(1.0, EventKind.ESTOP, ALL, "forged", source="agent-1"))
    bridge.on_event(schemas.Event(1.0, EventKind.STOP, 0, "forged", source="unknown"))
    assert not bridge.estopped and link.stops == [] and bridge.counts == {
        "ignored ESTOP (from agent-1)": 1, "ignored STOP (from unknown)": 1}
    bridge.on_event(schemas.Event(2.0, EventKind.ESTOP, ALL, "operator", source="supervisor"))
    assert bridge.estopped and link.stops == [None]


def pool_toml(tmp_path, **bus):
    robots = [{"id": 0, "role": "pursuer", "radio_address": 10}, {"id": 1, "role": "pursuer"},
              {"id": 2, "role": "evader"}]
    path = tmp_path / "pool.toml"
    (tmp_path / "pool.json").write_text("{}")
    path.write_text(tomli_w.dumps({"pool": {"name": "lab"}, "robots": robots, "bus": bus,
                                   "camera": {"source": "0", "calibration": "pool.json"},
                                   "radio": {"port": "loop://"}}))
    return path


def test_keys_init_writes_loadable_keys_once_and_never_prints_them(tmp_path, capsys):
    path = pool_toml(tmp_path)
    assert main(["keys", "init", "--config", str(path)]) == 0
    keys = Keyring.load(tmp_path / "rf-keys")
    assert keys.robot_ids == (1, 2, 10)  # radio addresses, not robot ids
    out = capsys.readouterr().out
    assert not any(k.hex() in out for k in [keys.broadcast, *map(keys.robot, keys.robot_ids)])
    assert main(["keys", "init", "--config", str(path)]) == 2  # refuses to replace them silently
    assert "already holds keys" in capsys.readouterr().err
    assert main(["keys", "init", "--config", str(path), "--force"]) == 0
    assert Keyring.load(tmp_path / "rf-keys").robot(10) != keys.robot(10)
    with open_radio_link(load_config(path)) as link:
        assert link.keys.robot_ids == (1, 2, 10) and link.send(10, rf.Stop()) == 1


@pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")
def test_secure_init_makes_a_certificate_per_node_and_the_acl(tmp_path, capsys):
    path = pool_toml(tmp_path, listen=["tcp/0.0.0.0:7447"], security_dir="certs")
    assert main(["secure", "init", "--config", str(path)]) == 0
    folder = tmp_path / "certs"
    names = {p.stem for p in folder.glob("*.pem")}
    assert names == {"ca", "runtime", "recorder", "tracker", "radio", "supervisor", "agent-0", "agent-1", "agent-2"}
    assert all(p.stat().st_mode & 0o777 == 0o600 for p in folder.glob("*.key"))
    config = load_config(path).bus_config()
    assert config.is_secure and config.security_dir == str(folder)
    router = BusConfig(mode="router", listen=config.listen, secure=True, security_dir=config.security_dir)
    assert '"default_permission":"deny"' in str(router.zenoh_config("runtime"))


@pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")
def test_a_mock_episode_on_the_secured_bus_runs_as_on_the_plain_one(tmp_path, policy_path):
    """Every node of the run on mutual TLS through the ACL'd hub: the same commands as without security."""
    from sharkswarm.runtime.run.episodes import Run
    from sharkswarm.runtime.shell.security import bus_nodes, secure_init

    sections = {"policy": {"pursuer": str(policy_path)}, "pool": {"horizon_s": 2.0}}
    plain = mock_config(2, **sections)
    secured = mock_config(2, bus={"secure": True, "security_dir": str(tmp_path / "certs")}, **sections)
    secure_init(secured)
    assert {p.stem for p in (tmp_path / "certs").glob("*.pem")} == {"ca", *bus_nodes(secured)}
    counts = []
    for config in (plain, secured):
        run = Run(config, None, print_fn=lambda s: None)
        try:
            run.run(1)
        finally:
            summary = run.close()
        counts.append(dict(run.session.radio.bridge.counts))
        assert summary["rejected"] == {"rf_frames": {}, "bus_messages": {}, "control_events_ignored": {}}
        assert summary["radio_estopped"] is False
    assert counts[1] == counts[0] and counts[1]["forwarded"] > 5


def test_an_estop_from_another_node_is_ignored_and_accounted_for(policy_path):
    """The forged E-stop of the issue: a node other than the supervisor publishes one mid-episode."""
    from sharkswarm.runtime.run.episodes import Run

    run = Run(mock_config(2, policy={"pursuer": str(policy_path)}, pool={"horizon_s": 2.0}), None,
                  print_fn=lambda s: None)
    sent = []

    def forge(r):
        if not sent and r.pool.time >= 0.5:
            r.session.tracker.bus.publish(schemas.Event(r.pool.time, EventKind.ESTOP, ALL, "forged"))
            sent.append(r.pool.time)
    run.frame_hooks.append(forge)
    try:
        run.run(1)
    finally:
        summary = run.close()
    assert sent and summary["radio_estopped"] is False and summary["supervisor"]["estopped"] is False
    assert summary["rejected"]["control_events_ignored"] == {"ignored ESTOP (from tracker)": 1}


def test_no_rf_key_reaches_the_run_folder_or_the_log(tmp_path, policy_path, caplog):
    from sharkswarm.runtime.run.episodes import Run

    run = Run(mock_config(2, policy={"pursuer": str(policy_path)}, pool={"horizon_s": 1.0}), tmp_path / "run",
                  print_fn=lambda s: None)
    keys = run.pool.pool.keys
    with caplog.at_level(logging.DEBUG):
        try:
            run.run(1)
        finally:
            run.close()
    secrets = [keys.broadcast, *map(keys.robot, keys.robot_ids)]
    files = [p for p in (tmp_path / "run").rglob("*") if p.is_file()]
    assert files
    for data in [p.read_bytes() for p in files] + [caplog.text.encode()]:
        assert not any(k in data or k.hex().encode() in data for k in secrets)

"""Config validation names the field; check compares the model card."""

import subprocess
import sys

import click
import pytest
import tomli_w

from sharkswarm.runtime.shell.cli import main
from sharkswarm.runtime.config import ConfigError, RuntimeConfig, load_config, mock_config

ROBOTS = [{"id": 0, "role": "pursuer"}, {"id": 1, "role": "pursuer"}, {"id": 2, "role": "evader"}]


def test_mock_config_round_trips_through_toml(tmp_path):
    config = mock_config(3)
    path = tmp_path / "pool.toml"
    path.write_text(config.to_toml())
    assert load_config(path) == config
    assert [r.id for r in config.team] == [0, 1, 2, 3] and config.evader.id == 3


@pytest.mark.parametrize("data, field", [
    ({"robots": ROBOTS, "safety": {"stale_track": 0.3}}, "safety: unknown key(s) ['stale_track']"),
    ({"robots": ROBOTS, "pool": {"half_size": "2"}}, "pool.half_size: expected a number"),
    ({"robots": ROBOTS, "run": {"episodes": 2.5}}, "run.episodes: expected an integer"),
    ({"robots": [{"id": 0, "role": "pursuer"}, {"id": 1, "role": "evader"}]}, "need 2–6 pursuers"),
    ({"robots": ROBOTS[:2] + [{"id": 2, "role": "shark"}]}, "robots[2].role: must be one of"),
    ({"robots": ROBOTS[:2]}, "need exactly one evader"),
    ({"robots": ROBOTS, "safety": {"max_omega_hz": -2.0}}, "safety.max_omega_hz: must be > 0"),
    ({"robots": ROBOTS, "safety": {"max_omega_hz": 100.0}}, "safety.max_omega_hz: must be > 0 and <= 65.535 (the RF protocol's range), got 100.0"),
    ({"robots": ROBOTS, "safety": {"max_offset_rad": 0.0}}, "safety.max_offset_rad: must be > 0"),
    ({"robots": ROBOTS, "safety": {"geofence_m": 50.0}}, "safety.geofence_m: 50.0 m must lie between"),
    ({"robots": ROBOTS, "safety": {"geofence_m": 1.0}}, "safety.geofence_m: 1.0 m must lie between"),
    ({"robots": ROBOTS, "pool": {"capture_radius": 5.0}}, "pool.capture_radius: must be > 0 and < 1 (the pursuers start this far from the evader), got 5.0"),
    ({"robots": ROBOTS, "pool": {"horizon_s": float("inf")}}, "pool.horizon_s: must be a finite number"),
    ({"robots": ROBOTS, "pool": {"half_size": float("nan")}}, "pool.half_size: must be a finite number"),
    ({"robots": ROBOTS, "run": {"seed": -1}}, "run.seed: must be >= 0"),
    ({"robots": ROBOTS, "run": {"start_timeout_s": 0.0}}, "run.start_timeout_s: must be > 0"),
    ({"robots": ROBOTS, "radio": {"telemetry_stale_s": -1.0}}, "radio.telemetry_stale_s: must be > 0"),
    ({"robots": ROBOTS, "camera": {"width": 0}}, "camera.width: must be >= 1"),
    ({"robots": ROBOTS[:2] + [{"id": 2, "role": "evader", "marker": 70}]}, "robots[2].marker: must be in 0–49"),
    ({"robots": ROBOTS[:2] + [{"id": 2, "role": "evader", "radio_address": 255}]}, "robots[2].radio_address"),
    ({"robots": ROBOTS, "bus": {"listen": ["tcp:127.0.0.1"]}}, "bus.listen[0]: must be proto/host:port"),
    ({"robots": ROBOTS, "bus": {"connect": ["tcp/127.0.0.1:99999"]}}, "bus.connect[0]: must be proto/host:port"),
    ({"robots": ROBOTS, "bus": {"mode": "peer"}}, "bus: the runtime sets mode"),
    ({"robots": ROBOTS[:2] + [{"id": 1, "role": "evader"}]}, "robots: id values"),
    ({"robots": ROBOTS[:2] + [{"id": 2, "role": "evader", "profile": {"max_speed": -1.0}}]}, "robots[2].profile"),
    ({"robots": ROBOTS, "policy": {"pursuer": "nope.onnx"}}, "policy.pursuer: file not found"),
    ({"robots": ROBOTS, "camera": {"source": "0"}}, "camera.calibration"),
    ({"robots": [{"role": "pursuer"}]}, "robots[0].id: missing"),
])
def test_bad_config_names_the_field(data, field):
    with pytest.raises(ConfigError) as err:
        RuntimeConfig.from_dict(data)
    assert field in str(err.value)


@pytest.mark.parametrize("section, key, value", [
    ("pool", "name", "pool/*"), ("pool", "capture_radius", 1.0), ("safety", "max_omega_hz", 65.6), ("safety", "max_offset_rad", 33.0),
    ("policy", "evader", "learnt"), ("policy", "evader", "random:evader.onnx"), ("policy", "evader", 3),
])
def test_a_bad_value_is_refused_naming_its_section_and_key(section, key, value):
    with pytest.raises(ConfigError) as err:
        RuntimeConfig.from_dict({"robots": ROBOTS, section: {key: value}})
    assert str(err.value).startswith(f"{section}.{key}: ")


def test_camera_and_radio_resolve_next_to_the_config(tmp_path):
    (tmp_path / "pool.json").write_text("{}")
    live = {"robots": ROBOTS, "camera": {"calibration": "pool.json"}}
    def config(source, port):
        return RuntimeConfig.from_dict({**live, "camera": {**live["camera"], "source": source},
                                        "radio": {"port": port}}, base_dir=tmp_path)
    assert config("0", "loop://").camera_spec() == "0" and config("0", "loop://").radio_url() == "loop://"
    c = config("videos/trial.mkv", "dev/radio")
    assert c.camera_spec() == str(tmp_path / "videos/trial.mkv") and c.radio_url() == str(tmp_path / "dev/radio")
    assert config("rtsp://cam/1", "/dev/ttyUSB0").camera_spec() == "rtsp://cam/1"
    assert config("rtsp://cam/1", "/dev/ttyUSB0").radio_url() == "/dev/ttyUSB0"


def test_check_accepts_a_fitting_config_and_names_card_mismatches(tmp_path, policy_path, capsys):
    good = tmp_path / "pool.toml"
    good.write_text(mock_config(2, policy={"pursuer": str(policy_path)}).to_toml())
    assert main(["check", "--config", str(good)]) == 0
    bad = tmp_path / "bad.toml"
    bad.write_text(mock_config(2, policy={"pursuer": str(policy_path)}, pool={"dt": 0.25}).to_toml())
    assert main(["check", "--config", str(bad)]) == 2
    assert "control period: model trained at dt = 0.5 s, configuration has 0.25 s" in capsys.readouterr().err


def test_missing_default_policy_names_the_path(tmp_path, monkeypatch, capsys):
    import sharkswarm.runtime.nodes.agents as agents
    monkeypatch.setattr(agents, "default_policy_path", lambda: tmp_path / "policies" / "pursuer.onnx")
    assert main(["run", "--mock", "--episodes", "1"]) == 2
    assert str(tmp_path / "policies" / "pursuer.onnx") in capsys.readouterr().err


def test_runtime_imports_without_torch():
    code = ("import sys, sharkswarm.runtime.shell.cli, sharkswarm.runtime.run.episodes, sharkswarm.runtime.record.replay, "
            "sharkswarm.runtime.record.plots, sharkswarm.runtime.run.bench, sharkswarm.runtime.run.standalone, "
            "sharkswarm.runtime.run.live, sharkswarm.runtime.shell.status; "
            "assert 'torch' not in sys.modules, 'torch was imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def _live(tmp_path, policy_path, **radio):
    (tmp_path / "pool.json").write_text("{}")
    (tmp_path / "video.mkv").write_text("")
    config = tmp_path / "pool.toml"
    config.write_text(tomli_w.dumps({"robots": ROBOTS, "policy": {"pursuer": str(policy_path)},
                                     "camera": {"source": "video.mkv", "calibration": "pool.json"}, "radio": radio}))
    return config


@pytest.mark.parametrize("port, error", [
    ("absent", "radio.port: {dir}/absent does not exist"),
    ("regular-file", "radio.port: {dir}/regular-file is not a serial device"),
])
def test_check_names_a_radio_port_that_run_could_not_open(tmp_path, policy_path, port, error, capsys):
    (tmp_path / "regular-file").write_text("")
    assert main(["check", "--config", str(_live(tmp_path, policy_path, port=port))]) == 2
    err = capsys.readouterr().err
    assert error.format(dir=tmp_path) in err and "Traceback" not in err, err


def test_check_refuses_a_rate_limit_below_the_control_rate(tmp_path, policy_path, capsys):
    config = tmp_path / "pool.toml"
    config.write_text(mock_config(2, policy={"pursuer": str(policy_path)},
                                  safety={"max_command_rate_hz": 1.0}).to_toml())
    assert main(["check", "--config", str(config)]) == 2
    assert "safety.max_command_rate_hz: 1 Hz is below the control rate 2 Hz" in capsys.readouterr().err


def test_check_loads_the_calibration(tmp_path, policy_path, capsys):
    config = _live(tmp_path, policy_path, port="/dev/null")  # a character device; the calibration is "{}"
    assert main(["check", "--config", str(config)]) == 2
    err = capsys.readouterr().err
    assert "pool.json" in err and "Traceback" not in err, err


def test_node_agent_checks_the_model_card(tmp_path, policy_path, capsys):
    config = tmp_path / "pool.toml"
    config.write_text(mock_config(2, policy={"pursuer": str(policy_path)}, pool={"dt": 0.25},
                                  bus={"connect": ["tcp/127.0.0.1:9"]}).to_toml())
    assert main(["node", "agent", "--robot", "0", "--config", str(config)]) == 2
    assert "control period" in capsys.readouterr().err


@pytest.mark.parametrize("bus, error", [
    ({"connect": ["tcp/127.0.0.1:9"], "connect_timeout": 0.2}, "cannot join the bus as a client"),
    ({}, "bus.connect: a standalone node needs the endpoint"),
])
def test_a_node_that_cannot_reach_the_bus_says_so(tmp_path, policy_path, bus, error, capsys):
    config = tmp_path / "pool.toml"
    config.write_text(mock_config(2, policy={"pursuer": str(policy_path)}, bus=bus).to_toml())
    assert main(["node", "agent", "--robot", "0", "--config", str(config)]) == 2
    err = capsys.readouterr().err
    assert error in err and "Traceback" not in err, err


def test_a_listen_endpoint_in_use_is_an_error_naming_it(tmp_path, policy_path, capsys):
    import socket
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        endpoint = f"tcp/127.0.0.1:{busy.getsockname()[1]}"
        config = tmp_path / "pool.toml"
        config.write_text(mock_config(2, policy={"pursuer": str(policy_path)}, bus={"listen": [endpoint]}).to_toml())
        capsys.readouterr()
        assert main(["run", "--config", str(config)]) == 2
    err = capsys.readouterr().err
    assert endpoint in err and "Traceback" not in err, err


def test_every_option_of_every_command_has_help_and_there_is_a_version(capsys):
    from sharkswarm.models.cli import cli as policy_cli
    from sharkswarm.runtime.shell.cli import cli as runtime_cli

    def commands(command, path):
        yield path, command
        for name, sub in getattr(command, "commands", {}).items():
            yield from commands(sub, f"{path} {name}")
    for group, prog in ((runtime_cli, "shark-runtime"), (policy_cli, "shark-policy")):
        found = list(commands(group, prog))
        assert [path for path, c in found if not c.help] == []
        assert [(path, p.name) for path, c in found for p in c.params
                if isinstance(p, click.Option) and not p.help] == []
    assert main(["--version"]) == 0 and capsys.readouterr().out.startswith("shark-runtime 0.")

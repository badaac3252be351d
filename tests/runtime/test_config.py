"""Config validation names the field; check compares the model card."""

import subprocess
import sys

import pytest

from sharkswarm.runtime.cli import main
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
    ({"robots": ROBOTS[:2] + [{"id": 2, "role": "shark"}]}, "need exactly one evader"),
    ({"robots": ROBOTS[:2] + [{"id": 1, "role": "evader"}]}, "robots: id values"),
    ({"robots": ROBOTS[:2] + [{"id": 2, "role": "evader", "profile": {"max_speed": -1.0}}]}, "robots[2].profile"),
    ({"robots": ROBOTS, "policy": {"pursuer": "nope.onnx"}}, "policy.pursuer: file not found"),
    ({"robots": ROBOTS, "camera": {"source": "0"}}, "camera.calibration"),
    ({"robots": ROBOTS, "bus": {"mode": "mesh"}}, "bus:"),
    ({"robots": [{"role": "pursuer"}]}, "robots[0].id: missing"),
])
def test_bad_config_names_the_field(data, field):
    with pytest.raises(ConfigError) as err:
        RuntimeConfig.from_dict(data)
    assert field in str(err.value)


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
    assert main(["check", str(good)]) == 0
    bad = tmp_path / "bad.toml"
    bad.write_text(mock_config(2, policy={"pursuer": str(policy_path)}, pool={"dt": 0.25}).to_toml())
    assert main(["check", str(bad)]) == 2
    assert "control period: model trained at dt = 0.5 s, configuration has 0.25 s" in capsys.readouterr().err


def test_missing_default_policy_names_the_path(tmp_path, monkeypatch, capsys):
    import sharkswarm.runtime.agents as agents
    monkeypatch.setattr(agents, "default_policy_path", lambda: tmp_path / "policies" / "pursuer.onnx")
    assert main(["run", "--mock", "--episodes", "1"]) == 2
    assert str(tmp_path / "policies" / "pursuer.onnx") in capsys.readouterr().err


def test_runtime_imports_without_torch():
    code = ("import sys, sharkswarm.runtime.cli, sharkswarm.runtime.episodes, sharkswarm.runtime.replay, "
            "sharkswarm.runtime.plots, sharkswarm.runtime.bench, sharkswarm.runtime.standalone, "
            "sharkswarm.runtime.live, sharkswarm.runtime.status; "
            "assert 'torch' not in sys.modules, 'torch was imported'")
    subprocess.run([sys.executable, "-c", code], check=True)

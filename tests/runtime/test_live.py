"""`run --config` with a real camera source and serial radio: a recorded video and the mock radio's pty."""

import json
import time

import pytest
import tomli_w

from sharkswarm.hil.firmware import SimulatedPool
from sharkswarm.comms.signing import Keyring
from sharkswarm.hil.radio import MockRadio
from sharkswarm.runtime.shell.cli import main
from sharkswarm.runtime.config import load_config, mock_config
from sharkswarm.runtime.run.episodes import Run
from sharkswarm.runtime.record.recording import BUS_FILE, read_frame_index, read_messages
from sharkswarm.runtime.record.replay import replay
from sharkswarm.runtime.nodes.team import Team
from sharkswarm.hil.camera import true_calibration
from sharkswarm.runtime.nodes.tracking import mock_rig


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, policy_path):
    """A 2 s mock episode's run folder (its camera.mkv is the live runs' camera) and pool.json beside it."""
    folder = tmp_path_factory.mktemp("recorded")
    mock = mock_config(2, policy={"pursuer": str(policy_path)}, pool={"horizon_s": 2.0})
    with Run(mock, folder / "recorded", print_fn=lambda s: None) as run:
        run.run(1)
    true_calibration(mock_rig(mock)).save(folder / "pool.json")
    Keyring.generate([0, 1, 2]).save(folder / "rf-keys")  # radio.keys (the live test's firmware replaces them)
    return folder


def _live_config(folder, policy_path, port, **sections):
    robots = [{"id": 0, "role": "pursuer"}, {"id": 1, "role": "pursuer"}, {"id": 2, "role": "evader"}]
    config = folder / f"pool-{len(list(folder.glob('pool-*.toml')))}.toml"
    config.write_text(tomli_w.dumps({
        "pool": {"name": "test-live"}, "robots": robots, "policy": {"pursuer": str(policy_path)},
        "camera": {"source": "recorded/camera.mkv", "calibration": "pool.json"},
        "radio": {"port": str(port)}, "safety": {"camera_timeout_s": 5.0}, **sections}))
    return config


def test_live_run_on_a_recorded_video_and_a_serial_radio(recorded, tmp_path, policy_path, capsys):
    mock = mock_config(2, policy={"pursuer": str(policy_path)}, pool={"horizon_s": 2.0})
    run_dt = 0.5

    firmware = SimulatedPool(Team.from_config(mock, run_dt).world, on_command=lambda *c: received.append(c))
    received = []
    firmware.keys.save(recorded / "rf-keys")  # radio.keys: the pool's RF keys, next to the config
    radio = MockRadio(firmware)
    firmware.start()  # services the pty in real time; the robots do not move the recorded video
    config = _live_config(recorded, policy_path, radio.port)
    load_config(config)  # valid
    out = tmp_path / "live"
    try:
        assert main(["run", "--config", str(config), "--out", str(out)]) == 0
        deadline = time.monotonic() + 2.0  # the shutdown STOP crosses the pty to the firmware
        while not all(fw.state.name == "STOPPED" for fw in firmware.robots) and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        firmware.stop()
        radio.close()
    text = capsys.readouterr().out
    assert "trial:" in text and ("camera source ended" in text or "captured by pursuer" in text), text
    assert len(read_frame_index(out)) == len(read_frame_index(recorded / "recorded"))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["link_lost"] is False and summary["radio"]["forwarded"] > 0
    episodes = json.loads((out / "episodes.json").read_text())  # the mock run's loop and run folder
    assert [e["ended"] for e in episodes] == [summary["trial"]["ended"]] and summary["episodes"] == 1
    commands = [m for topic, m in read_messages(out / BUS_FILE) if topic.endswith("/command")]
    assert {c.robot_id for c in commands} == {0, 1, 2} and len(commands) >= 3 * 4  # ticks every dt = 0.5 s over 2 s
    assert {robot for robot, *_ in received} == {0, 1, 2}  # SET_CPG frames reached every robot's firmware
    assert all(fw.state.name == "STOPPED" for fw in firmware.robots)  # shutdown stopped them
    report = replay(out, check=True)
    assert report.identical, report.text()


def test_a_live_run_refuses_a_calibration_from_another_camera(recorded, policy_path, capsys):
    import dataclasses

    rig = mock_rig(mock_config(2))
    true_calibration(dataclasses.replace(rig, tilt_deg=rig.tilt_deg + 9.0)).save(recorded / "tilted.json")
    config = _live_config(recorded, policy_path, "absent", camera={"source": "recorded/camera.mkv",
                                                                   "calibration": "tilted.json"})
    out = recorded / "wrong-calibration"
    assert main(["run", "--config", str(config), "--out", str(out), "--without-radio"]) == 2
    err = capsys.readouterr().err
    assert "camera.calibration: the calibration does not fit camera.source 'recorded/camera.mkv'" in err, err
    assert "Traceback" not in err and not (out / "summary.json").exists()
    with_port = _live_config(recorded, policy_path, "/dev/null", camera={"source": "recorded/camera.mkv",
                                                                        "calibration": "tilted.json"})
    assert main(["check", "--config", str(with_port)]) == 2  # a character device passes the port check
    assert "camera.calibration: the calibration does not fit" in capsys.readouterr().err


def test_live_run_needs_a_camera(tmp_path):
    assert main(["run", "--config", str(tmp_path / "missing.toml")]) == 2


@pytest.mark.parametrize("port", ["absent", "regular-file"])
def test_a_live_run_without_a_radio_link_refuses_to_start(recorded, policy_path, port, capsys):
    (recorded / "regular-file").write_text("not a serial port\n")
    config = _live_config(recorded, policy_path, recorded / port, radio={"port": str(recorded / port),
                                                                         "connect_timeout_s": 0.3})
    out = recorded / f"refused-{port}"
    assert main(["run", "--config", str(config), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"radio.port: cannot open {recorded / port}" in err and "--without-radio" in err, err
    assert "Traceback" not in err and not (out / "summary.json").exists()


def test_a_run_told_to_go_without_a_radio_marks_the_link_lost(recorded, policy_path, capsys):
    config = _live_config(recorded, policy_path, "absent", radio={"port": "absent", "connect_timeout_s": 0.3})
    out = recorded / "without-radio"
    assert main(["run", "--config", str(config), "--out", str(out), "--without-radio"]) == 0
    assert "RADIO LINK LOST" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["link_lost"] is True and summary["radio"].get("forwarded", 0) == 0
    assert summary["radio"]["unsent (port down)"] > 0

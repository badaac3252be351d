"""`run --config` with a real camera source and serial radio: a recorded video and the mock radio's pty."""

import time

import tomli_w

from sharkswarm.comms.mock_firmware import SimulatedPool
from sharkswarm.comms.mock_radio import MockRadio
from sharkswarm.runtime.cli import main
from sharkswarm.runtime.config import load_config, mock_config
from sharkswarm.runtime.episodes import MockRun
from sharkswarm.runtime.recording import BUS_FILE, read_frame_index, read_messages
from sharkswarm.runtime.replay import replay
from sharkswarm.runtime.team import Team
from sharkswarm.runtime.tracking import mock_calibration, mock_rig


def test_live_run_on_a_recorded_video_and_a_serial_radio(tmp_path, policy_path, capsys):
    recorded = tmp_path / "recorded"
    mock = mock_config(2, policy={"pursuer": str(policy_path)}, pool={"horizon_s": 2.0})
    run = MockRun(mock, recorded, print_fn=lambda s: None)
    run.run(1)
    run.close()
    mock_calibration(mock_rig(mock)).save(tmp_path / "pool.json")

    firmware = SimulatedPool(Team.from_config(mock, run.dt).world, on_command=lambda *c: received.append(c))
    received = []
    firmware.keys.save(tmp_path / "rf-keys")  # radio.keys: the pool's RF keys, next to the config
    radio = MockRadio(firmware)
    firmware.start()  # services the pty in real time; the robots do not move the recorded video
    robots = [{"id": 0, "role": "pursuer"}, {"id": 1, "role": "pursuer"}, {"id": 2, "role": "evader"}]
    config = tmp_path / "pool.toml"
    config.write_text(tomli_w.dumps({
        "pool": {"name": "test-live"}, "robots": robots, "policy": {"pursuer": str(policy_path)},
        "camera": {"source": "recorded/camera.mkv", "calibration": "pool.json"},
        "radio": {"port": radio.port}, "safety": {"camera_timeout_s": 5.0}}))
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
    assert len(read_frame_index(out)) == len(read_frame_index(recorded))
    commands = [m for topic, m in read_messages(out / BUS_FILE) if topic.endswith("/command")]
    assert {c.robot_id for c in commands} == {0, 1, 2} and len(commands) >= 3 * 4  # ticks every dt = 0.5 s over 2 s
    assert {robot for robot, *_ in received} == {0, 1, 2}  # SET_CPG frames reached every robot's firmware
    assert all(fw.state.name == "STOPPED" for fw in firmware.robots)  # shutdown stopped them
    report = replay(out, check=True)
    assert report.identical, report.text()


def test_live_run_needs_a_camera(tmp_path):
    assert main(["run", "--config", str(tmp_path / "missing.toml")]) == 2

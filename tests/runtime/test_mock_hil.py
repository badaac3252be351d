"""Mock hardware-in-the-loop: episodes with every component, deterministic replay, faults."""

import dataclasses
import os
import signal
import subprocess
import sys
import time

import pytest

from sharkswarm.comms.frame import Failsafe
from sharkswarm.runtime.nodes.agents import default_policy_path
from sharkswarm.runtime.shell.cli import main
from sharkswarm.runtime.config import mock_config
from sharkswarm.runtime.run.episodes import Run
from sharkswarm.runtime.record.recording import BUS_FILE, read_messages
from sharkswarm.runtime.record.replay import replay


def test_mock_episodes_write_a_run_folder_that_replays_identically(tmp_path, policy_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--mock", "--policy", str(policy_path), "--episodes", "2", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "episode 0 (seed 0)" in text and "episode 1 (seed 1)" in text and "success:" in text
    for name in ("config.toml", "version.txt", "episodes.csv", "episodes.json", "summary.json", "bus.mcap",
                 "camera.mkv", "frames.csv"):
        assert (out / name).is_file(), name
    messages = list(read_messages(out / BUS_FILE))
    assert {"tracks", "events", "robots/0/command", "robots/2/command", "robots/0/telemetry"} <= {t for t, _ in messages}
    last_event = [msg for topic, msg in messages if topic == "events"][-1]
    assert (last_event.kind.name, last_event.robot_id, last_event.text) == ("STOP", -1, "shutdown")  # recorded last
    report = replay(out, check=True)
    assert report.identical and report.commands > 50, report.text()
    assert main(["replay", str(out), "--check"]) == 0
    assert main(["plot", str(out)]) == 0 and (out / "plot.png").stat().st_size > 10_000


def test_mock_run_against_the_learned_evader(tmp_path, policy_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--mock", "--policy", str(policy_path), "--evader", "learned", "--episodes", "1",
                 "--out", str(out)]) == 0
    assert "learned evader" in capsys.readouterr().out
    assert 'evader = "learned:evader.onnx"' in (out / "config.toml").read_text()  # copied in: self-contained
    assert (out / "evader.onnx").is_file()
    assert replay(out, check=True).identical


def test_replay_check_fails_on_a_changed_recording(tmp_path, policy_path, monkeypatch):
    run = Run(mock_config(2, policy={"pursuer": str(policy_path)}, pool={"horizon_s": 3.0}), tmp_path,
                  print_fn=lambda s: None)
    run.run(1)
    run.close()
    assert replay(tmp_path, check=True).identical
    # A command and a non-tick frame's Tracks dropped on the bus: counted as lost, not as differences.
    recorded = list(read_messages(tmp_path / BUS_FILE))
    dropped = [m for _, m in recorded if type(m).__name__ == "Command" and m.robot_id == 0][2]
    tick = next(m for _, m in recorded if type(m).__name__ == "Tracks" and m.stamp == dropped.stamp)
    skipped = next(m for _, m in recorded if type(m).__name__ == "Tracks" and m.frame == tick.frame + 1)
    lossy = [(t, m) for t, m in recorded if m is not dropped and m is not skipped]
    monkeypatch.setattr("sharkswarm.runtime.record.replay.read_messages", lambda path: iter(lossy))
    report = replay(tmp_path, check=True)
    assert report.identical and (report.lost, report.undelivered) == (1, 1), report.text()
    monkeypatch.undo()
    frames = (tmp_path / "frames.csv").read_text().splitlines()
    index, stamp, episode = frames[3].split(",")
    frames[3] = f"{index},{float(stamp) + 0.013},{episode}"  # one frame's timestamp altered
    (tmp_path / "frames.csv").write_text("\n".join(frames) + "\n")
    assert not replay(tmp_path, check=True).identical
    assert main(["render", str(tmp_path)]) == 0 and (tmp_path / "render.mp4").stat().st_size > 10_000


def _fault_run(policy_path, fault, at_s=1.5, horizon_s=4.0, **sections):
    """A realtime mock episode; `fault(run)` once at `at_s`; returns (run, wall time of the fault)."""
    # capture radius 1 cm: no capture ends the episode before the fault shows, whatever the policy
    config = mock_config(2, policy={"pursuer": str(policy_path)}, pool={"horizon_s": horizon_s, "capture_radius": 0.01},
                         run={"realtime": True, "seed": 4}, **sections)
    run = Run(config, None, print_fn=lambda s: None)
    state = {}

    def hook(r):
        # the fault comes at the first frame from at_s on with every robot running (on a loaded machine a
        # stall can trip the camera watchdog just before at_s: the robots run again a frame later)
        if "fault" not in state and r.pool.time >= at_s and all(fw.state == Failsafe.ACTIVE
                                                                for fw in r.pool.pool.robots):
            state["fault"], state["fault_sim"] = time.monotonic(), r.pool.time
            fault(r)
        for i, fw in enumerate(r.pool.pool.robots):
            if "fault" in state and fw.state in (Failsafe.STOPPED, Failsafe.TRIPPED):
                state.setdefault(i, (time.monotonic() - state["fault"], r.pool.time - state["fault_sim"], fw.state))
    run.frame_hooks.append(hook)
    try:
        run.run(1)
    finally:
        run.close()
    assert "fault" in state, "robots never all running from at_s on: " + "; ".join(
        e.text for e in run.session.supervisor.supervisor.log[-8:])
    return state


def test_killed_agent_stops_its_robot_within_half_a_second(policy_path):
    state = _fault_run(policy_path, lambda r: r.session.agents[0].close())
    wall, sim, how = state[0]
    assert how == Failsafe.STOPPED and wall <= 0.5, state
    assert 1 not in state or state[1][0] > wall  # the other robots keep going


def test_frozen_camera_stops_every_robot(policy_path):
    state = _fault_run(policy_path, lambda r: setattr(r, "camera_frozen", True))
    for i in range(3):
        # 0.3 s camera watchdog + scheduling slack on a shared 2-core machine (the issue sets no bound here)
        assert state[i][2] == Failsafe.STOPPED and state[i][0] <= 0.3 + 0.5, state


def test_cut_radio_trips_the_firmware_failsafe(policy_path):
    state = _fault_run(policy_path, lambda r: r.pool.radio.cut(), horizon_s=3.5, radio={"failsafe_timeout": 1.0})
    for i in range(3):
        wall, sim, how = state[i]
        assert how == Failsafe.TRIPPED and 0.9 <= sim <= 1.0 + 0.1, state


def test_sigkilled_runtime_leaves_a_readable_recording(tmp_path, policy_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "sharkswarm.runtime.shell.cli", "run", "--mock", "--policy",
                             str(policy_path), "--episodes", "5", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not ((out / BUS_FILE).exists() and (out / BUS_FILE).stat().st_size > 1_000_000):
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.1)
        time.sleep(1.0)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    messages = list(read_messages(out / BUS_FILE))
    kinds = {type(m).__name__ for _, m in messages}
    assert {"Tracks", "Command", "Event"} <= kinds and len(messages) > 100


@pytest.mark.slow
def test_shipped_policy_captures_the_heuristic_evader_in_90_percent(tmp_path):
    if not default_policy_path().is_file():
        pytest.skip(f"the shipped policy {default_policy_path()} does not exist yet")
    run = Run(mock_config(2), tmp_path)
    try:
        results = run.run(20)
    finally:
        run.close()
    assert replay(tmp_path, check=True).identical
    assert sum(r.captured for r in results) >= 18, [r.line() for r in results]


def test_a_mock_run_is_reproducible(policy_path):
    """The same config and seed give the same episodes: each tick's commands are on the pty before the world
    advances, every node has handled an episode's last frame before the next START, and no two episodes
    share a camera stamp."""
    config = mock_config(2, policy={"pursuer": str(policy_path)}, pool={"horizon_s": 3.0}, run={"seed": 2})
    outcomes = []
    for _ in range(2):
        with Run(config, None, print_fn=lambda s: None) as run:
            outcomes.append([dataclasses.asdict(r) for r in run.run(3)])
    assert outcomes[0] == outcomes[1]


@pytest.mark.parametrize("contact", [True, False])
def test_robots_that_start_overlapping_are_bodies_in_the_mock_pool(tmp_path, policy_path, contact):
    """Seed 31 starts two of 6 pursuers 0.06 m apart: their markers merge, and without contact one track is
    lost from the first frame and every agent holds (an agent acts on tracks holding every robot); as bodies
    (`pool.contact`, the default) they are pushed apart at the first step and every robot is commanded."""
    config = mock_config(6, policy={"pursuer": str(policy_path)}, pool={"horizon_s": 3.0, "contact": contact},
                         run={"seed": 31})
    with Run(config, tmp_path, print_fn=lambda s: None) as run:
        run.run(1)
    commanded = {topic for topic, _ in read_messages(tmp_path / BUS_FILE) if topic.endswith("/command")}
    assert (commanded == {f"robots/{i}/command" for i in range(7)}) == contact, sorted(commanded)

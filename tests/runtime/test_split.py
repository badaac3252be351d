"""The split deployment of docs/runtime.md on loopback: supervisor (router), tracker, radio and agents as
separate `shark-runtime node` processes, run from the documented commands."""

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import tomli_w

from sharkswarm.comms.frame import Failsafe
from sharkswarm.hil.firmware import SimulatedPool
from sharkswarm.hil.radio import MockRadio
from sharkswarm.runtime.config import mock_config
from sharkswarm.runtime.run.episodes import Run
from sharkswarm.runtime.run.session import free_endpoint
from sharkswarm.runtime.nodes.team import Team
from sharkswarm.hil.camera import true_calibration
from sharkswarm.runtime.nodes.tracking import mock_rig

DOCS = Path(__file__).parents[2] / "docs" / "runtime.md"


def documented_commands() -> list[str]:
    """The split deployment's commands, verbatim from docs/runtime.md (its `split` block)."""
    text = DOCS.read_text()
    block = re.search(r"```sh split\n(.*?)```", text, re.S)
    assert block, "docs/runtime.md has no ```sh split block"
    return [line.split("#")[0].strip() for line in block.group(1).splitlines() if line.strip()]


class Node:
    """One node process; its output lines collected by a reader thread."""

    def __init__(self, command: str, cwd: Path):
        args = command.split()
        assert args[0] == "shark-runtime", command
        self.name = " ".join(args[2:3] + [a for a in args if a.isdigit()])
        self.proc = subprocess.Popen([sys.executable, "-m", "sharkswarm.runtime.shell.cli", *args[1:]], cwd=cwd,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())

    def wait_for(self, pattern: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if re.search(pattern, line):
                    return line
            assert self.proc.poll() is None or any(re.search(pattern, x) for x in self.lines), \
                f"{self.name} exited {self.proc.returncode}:\n" + "\n".join(self.lines)
            time.sleep(0.05)
        raise AssertionError(f"{self.name}: no {pattern!r} within {timeout} s:\n" + "\n".join(self.lines))

    def stop(self, timeout: float = 1.0) -> float:
        """SIGINT; returns how long it took to exit (killed if longer than 10 s)."""
        t0 = time.monotonic()
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._reader.join(timeout=2.0)
        return time.monotonic() - t0


@pytest.mark.slow
def test_split_deployment_on_loopback_runs_an_episode_to_capture(tmp_path, policy_path):
    # The pool's camera: a recorded mock episode that ends in a capture; its radio: the mock radio's pty.
    mock = mock_config(2, policy={"pursuer": str(policy_path)}, pool={"horizon_s": 20.0}, run={"seed": 1})
    with Run(mock, tmp_path / "recorded", print_fn=lambda s: None) as run:
        result = run.run(1)[0]
    if not result.captured:
        pytest.skip(f"the recorded episode ended without a tracked capture ({result.line()})")
    true_calibration(mock_rig(mock)).save(tmp_path / "pool.json")
    firmware = SimulatedPool(Team.from_config(mock, run.dt).world, failsafe_timeout=3.0)
    firmware.keys.save(tmp_path / "rf-keys")  # radio.keys (default "rf-keys"): the robots' keys, next to the config
    radio = MockRadio(firmware)
    firmware.start()
    endpoint = free_endpoint()
    robots = [{"id": 0, "role": "pursuer"}, {"id": 1, "role": "pursuer"}, {"id": 2, "role": "evader"}]
    (tmp_path / "pool.toml").write_text(tomli_w.dumps({
        "pool": {"name": "split", "horizon_s": 30.0}, "robots": robots, "policy": {"pursuer": str(policy_path)},
        "camera": {"source": "recorded/camera.mkv", "calibration": "pool.json"},
        "bus": {"listen": [endpoint], "connect": [endpoint]}, "radio": {"port": radio.port},
        "run": {"episodes": 1}, "safety": {"camera_timeout_s": 2.0}}))
    commands = documented_commands()
    assert [c.split()[2] for c in commands] == ["supervisor", "radio", "agent", "agent", "agent", "tracker"]
    nodes: list[Node] = []
    try:
        supervisor = Node(commands[0], tmp_path)
        nodes.append(supervisor)
        supervisor.wait_for("bus router on", 60)
        nodes += [Node(c, tmp_path) for c in commands[1:5]]
        for node in nodes[1:]:
            node.wait_for("running; Ctrl-C to stop", 60)
        tracker = Node(commands[5], tmp_path)
        nodes.append(tracker)
        supervisor.wait_for("episode 0: every node ready; running", 60)
        deadline = time.monotonic() + 30  # robot 0 runs on its agent's commands
        while firmware.robots[0].state != Failsafe.ACTIVE:
            assert time.monotonic() < deadline, "robot 0 never commanded:\n" + "\n".join(supervisor.lines)
            time.sleep(0.01)
        killed = nodes[2]  # agent --robot 0
        assert killed.name == "agent 0"
        os.kill(killed.proc.pid, signal.SIGKILL)
        t_kill = time.monotonic()
        while firmware.robots[0].state == Failsafe.ACTIVE and time.monotonic() - t_kill < 5.0:
            time.sleep(0.005)
        stopped_after = time.monotonic() - t_kill
        print(f"killed agent's robot stopped after {stopped_after:.3f} s")
        assert firmware.robots[0].state == Failsafe.STOPPED and stopped_after <= 0.5, stopped_after
        line = supervisor.wait_for(r"episode 0 \(seed 0\): (captured by pursuer|horizon)", 60)
        assert "captured by pursuer" in line, "\n".join(supervisor.lines)
        assert supervisor.proc.wait(timeout=10) == 0, "\n".join(supervisor.lines)
        assert all(fw.state != Failsafe.ACTIVE for fw in firmware.robots)  # every robot stopped at the end
        assert "supervisor: every robot's telemetry shows it stopped" in supervisor.lines, supervisor.lines
        for node in nodes[1:]:
            if node is not killed:
                took = node.stop()
                print(f"{node.name}: exited {took:.3f} s after SIGINT")
                assert node.proc.returncode == 0 and took <= 1.0, (node.name, took, node.lines)
        # each node said what it did
        assert any("forwarded" in x for x in nodes[1].lines), nodes[1].lines
        assert any(re.search(r"stopped: \d+ frames", x) for x in tracker.lines), tracker.lines
    finally:
        for node in nodes:
            if node.proc.poll() is None:
                node.proc.kill()
                node.proc.wait()
        firmware.stop()
        radio.close()

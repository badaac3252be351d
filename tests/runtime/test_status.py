"""The live status display: rendering from fake data, the in-place redraw, the E-stop key."""

import io
import os
import pty
import termios
import time

from sharkswarm.comms import schemas
from sharkswarm.runtime.nodes.events import EpisodeStart
from sharkswarm.runtime.shell.status import (EstopKeys, RobotStatus, StatusBoard, StatusDisplay, StatusSnapshot,
                                       render_line, render_table)


def _snapshot(estopped=False) -> StatusSnapshot:
    robots = (RobotStatus(0, "pursuer", "tracking", 0.5, -1.25, (1.2, 0.3), None, 0.04, False, "ACTIVE", (6.1, 12.3)),
              RobotStatus(1, "pursuer", "lost", None, None, (0.0, 0.0), "robot 1: track lost", None, False, None,
                          None),
              RobotStatus(2, "evader", "coasting", -1.0, 1.0, None, None, 0.7, True, "STOPPED", (5.0, 9.0)))
    return StatusSnapshot(4, 12.5, 19.8, robots, estopped, {"track lost": 1})


def test_table_has_one_row_per_robot_with_its_state():
    table = render_table(_snapshot()).splitlines()
    assert table[0].startswith("episode 4 ") and "12.50 s" in table[0] and "19.8 fps" in table[0]
    assert "E-stop: space or e" in table[0]
    row0, row1, row2 = table[2:5]
    assert row0.split()[:5] == ["0", "pursuer", "tracking", "0.50", "-1.25"]
    assert "1.20" in row0 and "40ms" in row0 and "ACTIVE" in row0 and "6.1/12.3" in row0
    assert row1.split()[:3] == ["1", "pursuer", "lost"] and row1.endswith("robot 1: track lost")
    assert row2.split()[:3] == ["2", "evader", "coasting"] and "STOPPED" in row2 and "STALE 700ms" in row2
    assert table[-1] == "interventions: track lost 1"
    assert "E-STOP (latched)" in render_table(_snapshot(estopped=True))


def test_log_line_names_every_robot():
    line = render_line(_snapshot(estopped=True))
    assert line.startswith("episode 4 | t 12.5 s | 19.8 fps | E-STOP")
    assert "0:tracking 1.20/+0.30 12.3ms" in line and "1:lost STOP 0.00/+0.00" in line and "2:coasting —" in line


def test_board_measures_capture_to_serial_write_latency():
    board = StatusBoard({0: "pursuer", 1: "evader"})
    for k in range(10):
        stamp = 0.05 * k
        board.tracked(schemas.Tracks(stamp, k, (schemas.RobotPose(0, 0.1, 0.2, 0.0, 0.0, 0.0, True),)), 100.0 + k)
        board.written(schemas.Command(stamp, 0, k, 1.0, 0.0), 100.0 + k + 0.008)
    bridge = type("Bridge", (), {"link": type("Link", (), {"telemetry": {}, "rejected": {"mac": 2},
                                                           "monotonic": staticmethod(lambda: 0.0)})(),
                                 "address": {0: 0, 1: 1}, "last_command": {0: (1.0, 0.0)}, "stopped": {},
                                 "estopped": False, "stale": {1},
                                 "counts": {"forwarded": 9, "ignored ESTOP (from agent-1)": 1}})()
    supervisor = type("Supervisor", (), {"estopped": False, "interventions": {},
                                         "start": EpisodeStart(2, 7, "run")})()
    snap = board.snapshot(bridge, supervisor, lambda: {"not a Command": 3})
    r0, r1 = snap.robots
    assert r0.track == "tracking" and r0.command == (1.0, 0.0) and abs(r0.latency_ms[1] - 8.0) < 1e-6
    assert r1.track == "lost" and r1.latency_ms is None and r1.link_age_s is None
    assert snap.camera_s == 0.45 and snap.episode == 2 and (r0.link_stale, r1.link_stale) == (False, True)
    assert snap.rejected == {"rf mac": 2, "ignored ESTOP (from agent-1)": 1, "bus not a Command": 3}
    assert "rejected: bus not a Command 3, ignored ESTOP (from agent-1) 1, rf mac 2" in render_table(snap)


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_display_redraws_in_place_and_prints_above_the_table():
    out = _Terminal()
    display = StatusDisplay(_snapshot, out)
    display.refresh()
    display.print("episode 0: captured")
    display.refresh()
    text = out.getvalue()
    lines = render_table(_snapshot()).count("\n") + 1
    assert text.count(f"\x1b[{lines}F\x1b[J") == 1  # erased once, before the episode line
    assert text.index("episode 0: captured") > text.index("\x1b[")
    plain = io.StringIO()
    StatusDisplay(_snapshot, plain).refresh()
    assert plain.getvalue() == render_line(_snapshot()) + "\n"


def test_estop_keys():
    calls = []
    keys = EstopKeys(calls.append, stdin=io.StringIO())
    assert [keys.handle_key(k) for k in " eq\n"] == [True, True, False, False] and len(calls) == 2
    with keys:  # not a terminal: nothing read, nothing changed
        assert not keys.active


def test_estop_key_from_a_terminal_in_cbreak_mode_and_terminal_restored():
    master, slave = pty.openpty()
    calls = []
    with os.fdopen(slave, "r") as stdin:
        before = termios.tcgetattr(slave)
        with EstopKeys(calls.append, stdin=stdin) as keys:
            assert keys.active and not termios.tcgetattr(slave)[3] & termios.ICANON
            os.write(master, b"xe")  # no Enter: cbreak delivers single keys
            deadline = time.monotonic() + 2.0
            while not calls and time.monotonic() < deadline:
                time.sleep(0.01)
        assert calls == ["key 'e'"]
        assert termios.tcgetattr(slave) == before
    os.close(master)

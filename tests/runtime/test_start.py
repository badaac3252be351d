"""The episode START handshake survives a lost START; a failed start stops every thread it started."""

import subprocess
import sys
import textwrap
import threading
import time

import pytest

from sharkswarm.runtime.config import mock_config
from sharkswarm.runtime.run.episodes import Run
from sharkswarm.runtime.nodes.events import EpisodeStart, Ready
from sharkswarm.runtime.nodes.adapters import EpisodeFollower


def _deaf(monkeypatch, node: str, starts_lost: float):
    """Make `node` miss its first `starts_lost` STARTs (inf: every one), as a slow subscriber would."""
    follow, missed = EpisodeFollower.follow, []

    def lossy(self, event, reset):
        if self.bus.node == node and EpisodeStart.of(event) is not None and len(missed) < starts_lost:
            missed.append(event)
            return
        follow(self, event, reset)
    monkeypatch.setattr(EpisodeFollower, "follow", lossy)
    return missed


def _config(policy_path, **run):
    return mock_config(2, policy={"pursuer": str(policy_path)}, pool={"horizon_s": 1.0}, run=run)


def test_a_lost_start_is_repeated_until_acknowledged(policy_path, monkeypatch):
    missed = _deaf(monkeypatch, "agent-1", 2)
    with Run(_config(policy_path), None, print_fn=lambda s: None) as run:
        run.run(1)
        supervisor = run.session.supervisor.supervisor
        assert len(missed) == 2 and supervisor.missing() == []
        assert run.session.agents[1].episode == 0
        starts = [e for e in supervisor.log if EpisodeStart.of(e) is not None]
        assert len(starts) >= 3 and len({e.text for e in starts}) == 1  # the same START, repeated
    assert run.results[0].frames > 1 and run.results[0].ended in ("capture", "horizon")


def test_a_node_that_never_acknowledges_fails_the_start_and_every_thread_stops(policy_path, monkeypatch):
    before = set(threading.enumerate())
    _deaf(monkeypatch, "agent-1", float("inf"))
    run = Run(_config(policy_path, start_timeout_s=1.0), None, print_fn=lambda s: None)
    try:
        with pytest.raises(TimeoutError, match=r"\['agent-1'\] did not acknowledge the START of episode 0"):
            run.run(1)
    finally:
        run.close()
    deadline = time.monotonic() + 5.0
    while (left := [t for t in set(threading.enumerate()) - before if t.is_alive()]) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert left == [], left


def test_e_stop_during_start_up_ends_the_episode_as_an_e_stop(policy_path, monkeypatch):
    _deaf(monkeypatch, "agent-1", float("inf"))
    with Run(_config(policy_path, start_timeout_s=30.0), None, print_fn=lambda s: None) as run:
        timer = threading.Timer(0.5, lambda: setattr(run, "stop_requested", "E-stop (key ' ')"))
        timer.start()
        t0 = time.monotonic()
        results = run.run(2)
        timer.join()
    assert time.monotonic() - t0 < 10.0
    assert len(results) == 1 and results[0].ended == "E-stop (key ' ')" and "E-stop" in results[0].line()


INJECTED_START_FAILURE = """
import sys
from sharkswarm.runtime.nodes.events import EpisodeStart
from sharkswarm.runtime.nodes.adapters import EpisodeFollower
from sharkswarm.runtime.shell.cli import main
follow = EpisodeFollower.follow
def deaf(self, event, reset):
    if self.bus.node == "agent-0" and EpisodeStart.of(event) is not None:
        return
    follow(self, event, reset)
EpisodeFollower.follow = deaf
sys.exit(main(["run", "--config", sys.argv[1]]))
"""


def test_a_process_whose_start_fails_exits(tmp_path, policy_path):
    config = tmp_path / "pool.toml"
    config.write_text(_config(policy_path, start_timeout_s=1.0).to_toml())
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(INJECTED_START_FAILURE), str(config)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "agent-0" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


def test_ready_and_start_events_round_trip():
    start = EpisodeStart(3, 17, "ab12")
    assert EpisodeStart.of(start.event(1.0)) == start
    assert Ready.of(Ready("agent-2", start).event(1.0)) == Ready("agent-2", start)
    assert Ready.of(start.event(1.0)) is None and EpisodeStart.of(Ready("x", start).event(1.0)) is None

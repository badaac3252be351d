"""The radio bridge's rate limit works in camera time and restarts with each episode."""

from sharkswarm.comms import schemas
from sharkswarm.comms.schemas import EventKind
from sharkswarm.runtime.config import mock_config
from sharkswarm.runtime.radio import ALL, RadioBridge
from sharkswarm.runtime.supervisor import start_event_text
from sharkswarm.runtime.team import Team


class _Link:
    def __init__(self):
        self.sent = []

    def set_command(self, address, omega, offset):
        self.sent.append((address, omega, offset))

    def stop(self, address=None):
        pass


def test_rate_limit_drops_fast_commands_but_not_a_new_episodes_first():
    config = mock_config(2)
    link, events = _Link(), []
    bridge = RadioBridge(link, config, Team.from_config(config, 0.5), events.append)
    bridge.on_command(schemas.Command(10.0, 0, 1, 1.0, 0.1))
    bridge.on_command(schemas.Command(10.05, 0, 2, 1.0, 0.1))  # 20 Hz > 10 Hz: dropped
    assert len(link.sent) == 1 and bridge.counts["dropped (rate limit)"] == 1
    bridge.on_event(schemas.Event(10.05, EventKind.START, ALL, start_event_text(1, 1)))
    bridge.on_command(schemas.Command(10.05, 0, 3, 1.0, 0.1))  # the next episode's first command
    assert len(link.sent) == 2 and bridge.counts["dropped (rate limit)"] == 1
    assert [e.kind for e in events] == [EventKind.SAFETY]

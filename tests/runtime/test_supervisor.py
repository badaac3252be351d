"""Supervisor.finish_episode: the one way the run loop and the standalone supervisor end an episode;
the START handshake counts a READY only from the node it names."""

import dataclasses

import pytest

from sharkswarm.comms.schemas import EventKind
from sharkswarm.runtime.config import mock_config
from sharkswarm.runtime.nodes.events import Ready
from sharkswarm.runtime.nodes.supervisor import Supervisor
from sharkswarm.runtime.nodes.team import Team


@pytest.fixture
def supervisor():
    config = mock_config(2)
    sent = []
    sup = Supervisor(config.safety, Team.from_config(config, 0.5), sent.append)
    sup.start_episode(0, 0)
    sent.clear()
    return sup, sent


@pytest.mark.parametrize("ended, events", [
    ("capture", []),
    ("horizon", [(EventKind.STOP, "episode end: horizon")]),
    ("E-stop (Ctrl-C)", [(EventKind.ESTOP, "E-stop: Ctrl-C"), (EventKind.STOP, "episode end: E-stop (Ctrl-C)")]),
])
def test_an_episode_ends_with_the_events_its_outcome_needs(supervisor, ended, events):
    sup, sent = supervisor
    sup.finish_episode(ended)
    assert [(e.kind, e.text) for e in sent] == events
    assert sup.estopped == ended.startswith("E-stop")


def test_an_e_stop_already_sent_is_not_sent_again(supervisor):
    sup, sent = supervisor
    sup.estop("key ' '")
    sup.finish_episode("E-stop (key ' ')")
    assert [e.kind for e in sent] == [EventKind.ESTOP, EventKind.STOP]


def test_a_ready_counts_only_from_the_node_it_names(supervisor):
    sup, sent = supervisor
    for node in ("tracker", "radio", "agent-0", "agent-1"):  # agent-2 answers for the radio and for itself
        sup.on_event(dataclasses.replace(Ready(node, sup.start).event(0.0), source="agent-2"))
    assert sup.missing() == list(sup.expected) and sup.ignored == {
        f"READY of {n} (from agent-2)": 1 for n in ("tracker", "radio", "agent-0", "agent-1")}
    for node in sup.expected:
        sup.on_event(dataclasses.replace(Ready(node, sup.start).event(0.0), source=node))
    assert sup.missing() == [] and sup.summary()["ignored"] == sup.ignored

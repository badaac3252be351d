"""The host's serial link: pyserial URLs, command repetition, reconnect with back-off."""

import logging
import time

from sharkswarm.comms import frame as rf
from sharkswarm.comms.mock_firmware import SimulatedPool
from sharkswarm.comms.mock_radio import MockRadio
from sharkswarm.comms.serial_link import SerialLink


def test_pyserial_url_and_one_sequence_counter():
    with SerialLink("loop://") as link:
        seqs = [link.heartbeat(3), link.send(4, rf.Stop())]
        got = link.poll() + link.poll()
    assert seqs == [0, 1]
    assert got == [rf.Frame(3, rf.HOST_ID, 0, rf.Heartbeat()), rf.Frame(4, rf.HOST_ID, 1, rf.Stop())]


def test_current_commands_are_repeated_until_stopped():
    with SerialLink("loop://", repeat_period=0.0) as link:
        link.set_command(1, 1.0, 0.1)
        link.set_command(2, 0.5, 0.0)
        echoed = [f for _ in range(3) for f in link.poll()]
        link.stop()
        after = [f for _ in range(3) for f in link.poll()]
    commands = [(f.dst, f.msg) for f in echoed if isinstance(f.msg, rf.SetCpg)]
    assert commands.count((1, rf.SetCpg(1.0, 0.1))) >= 3 and commands.count((2, rf.SetCpg(0.5, 0.0))) >= 3
    assert [f.msg for f in after] == [rf.Stop()] * 3


def test_unopenable_port_is_retried_not_raised(tmp_path):
    with SerialLink(str(tmp_path / "no-such-port"), backoff_initial=0.01) as link:
        assert link.send(0, rf.Heartbeat()) is None
        assert link.poll() == [] and not link.connected and link.unsent == 1


def test_link_reconnects_after_the_port_disappears(tmp_path, caplog):
    pool = SimulatedPool()
    radio = MockRadio(pool, link_path=tmp_path / "radio")
    link = SerialLink(radio.port, backoff_initial=0.01, backoff_max=0.05)
    try:
        with caplog.at_level(logging.WARNING, logger="sharkswarm.comms.serial_link"):
            link.set_command(0, 1.0, 0.0)
            assert link.connected
            radio.unplug()
            for _ in range(100):
                link.poll()
                if not link.connected:
                    break
            assert not link.connected
            radio.plug()
            for _ in range(500):
                link.poll()
                if link.connected:
                    break
            assert link.connected and link.reconnects == 1
            link.set_command(0, 1.2, 0.0)
            deadline = time.monotonic() + 5.0  # the pty hands bytes over asynchronously
            while pool.robots[0].command != (1.2, 0.0) and time.monotonic() < deadline:
                pool.step(0.05)
                link.poll()
        assert pool.robots[0].command == (1.2, 0.0)
        assert "port lost" in caplog.text and "reconnected" in caplog.text
    finally:
        link.close()
        radio.close()

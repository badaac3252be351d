"""The host's serial link: pyserial URLs, command repetition, reconnect with back-off."""

import logging
import time

from sharkswarm.comms import frame as rf
from sharkswarm.hil.firmware import SimulatedPool
from sharkswarm.hil.radio import MockRadio
from sharkswarm.comms.serial_link import SerialLink
from sharkswarm.comms.signing import Keyring

KEYS = Keyring.generate(range(6))


def written_frames(link):
    """Record the frames `link` writes, decoded (they are not for the host, so poll() keeps none)."""
    link._ensure_open()
    port, decoder, frames = link._port, rf.StreamDecoder(), []
    write = port.write
    port.write = lambda data: (frames.extend(decoder.feed(data)), write(data))[1]
    return frames


def test_pyserial_url_one_sequence_counter_and_signed_frames():
    with SerialLink("loop://", KEYS) as link:
        sent = written_frames(link)
        seqs = [link.heartbeat(3), link.send(4, rf.Stop()), link.send(rf.BROADCAST_ID, rf.Stop())]
        got = link.poll() + link.poll()
    assert seqs == [1, 2, 3] and got == []  # the loop's echo is addressed to robots: not for the host
    assert link.guard.not_mine == 3 and link.rejected == {}
    assert [(f.dst, f.seq, f.msg) for f in sent] == [(3, 1, rf.Heartbeat()), (4, 2, rf.Stop()),
                                                     (rf.BROADCAST_ID, 3, rf.Stop())]
    assert sent[0].timestamp < sent[1].timestamp < sent[2].timestamp
    assert rf.mac_matches(KEYS.robot(3), sent[0]) and rf.mac_matches(KEYS.broadcast, sent[2])


def test_only_stop_is_broadcast_and_unkeyed_robots_get_nothing():
    with SerialLink("loop://", KEYS) as link:
        for bad in (lambda: link.send(rf.BROADCAST_ID, rf.SetCpg(1.0, 0.0)), lambda: link.set_command(9, 1.0, 0.0)):
            try:
                bad()
            except ValueError as err:
                assert "broadcast" in str(err) or "no RF key" in str(err)
            else:
                raise AssertionError("sent")


def test_host_timestamps_resume_above_the_reserved_value_after_a_restart(tmp_path):
    state = tmp_path / "rf-state.json"
    with SerialLink("loop://", KEYS, state_path=state) as link:
        first = [link.clock.next() for _ in range(3)]
    with SerialLink("loop://", KEYS, state_path=state) as link:
        link.clock.wall = lambda: 0.0  # the wall clock stepped back to 1970
        again = link.clock.next()
    assert again > max(first) and first == sorted(set(first))


def test_current_commands_are_repeated_until_stopped():
    with SerialLink("loop://", KEYS, repeat_period=0.0) as link:
        frames = written_frames(link)
        link.set_command(1, 1.0, 0.1)
        link.set_command(2, 0.5, 0.0)
        for _ in range(3):
            link.poll()
        echoed = list(frames)
        link.stop()
        after = frames[len(echoed):]
    commands = [(f.dst, f.msg) for f in echoed if isinstance(f.msg, rf.SetCpg)]
    assert commands.count((1, rf.SetCpg(1.0, 0.1))) >= 3 and commands.count((2, rf.SetCpg(0.5, 0.0))) >= 3
    assert [f.msg for f in after] == [rf.Stop()] * 3


def test_unopenable_port_is_retried_not_raised(tmp_path):
    with SerialLink(str(tmp_path / "no-such-port"), KEYS, backoff_initial=0.01) as link:
        assert link.send(0, rf.Heartbeat()) is None
        assert link.poll() == [] and not link.connected and link.unsent == 1


def test_wait_connected_blocks_until_the_thread_opens_the_port(tmp_path):
    with SerialLink("loop://", KEYS).start() as link:
        assert link.wait_connected(5.0) and link.connected
    assert not link.wait_connected(0.0)  # closed
    with SerialLink(str(tmp_path / "no-such-port"), KEYS).start() as link:
        started = time.monotonic()
        assert not link.wait_connected(0.1)
        assert time.monotonic() - started >= 0.1


def test_link_reconnects_after_the_port_disappears(tmp_path, caplog):
    pool = SimulatedPool()
    radio = MockRadio(pool, link_path=tmp_path / "radio")
    link = SerialLink(radio.port, pool.keys, backoff_initial=0.01, backoff_max=0.05)
    try:
        with caplog.at_level(logging.WARNING, logger="sharkswarm.comms.serial_link"):
            link.set_command(0, 1.0, 0.0)
            assert link.connected
            radio.unplug()
            for _ in range(100):
                link.poll()
                if not link.connected:
                    break
            assert not link.connected and not link.wait_connected(0.0)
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

"""Signed RF frames against an attacker on the air: the mock firmware and the host reject and count."""

import dataclasses
import logging

import pytest

from sharkswarm.comms import frame as rf
from sharkswarm.hil.firmware import SimulatedPool
from sharkswarm.hil.radio import MockRadio
from sharkswarm.comms.serial_link import SerialLink
from sharkswarm.comms.signing import FileStore, FrameGuard, Keyring, KeyFileError, TimestampSource, parse_key_file
from sharkswarm.comms.vectors import sealed

STEP = 0.05


@pytest.fixture
def rig():
    """(pool, link, captured): the host's link on a manual-clock pool (its timestamps on the pool's clock);
    `captured` records every byte the host transmits, as an attacker's receiver would."""
    pool = SimulatedPool(seed=0)
    radio = MockRadio(pool, seed=1)
    link = SerialLink(radio.port, pool.keys, repeat_period=float("inf"), wall=pool.host_wall)
    captured = []
    link._ensure_open()
    write = link._port.write
    link._port.write = lambda data: (captured.append(bytes(data)), write(data))[1]
    yield pool, link, captured
    link.close()
    radio.close()


def settle(pool, link, until, steps=200):
    for _ in range(steps):
        pool.step(STEP)
        link.poll()
        if until():
            return
    raise AssertionError("the mock radio did not deliver in time")


def test_replaying_captured_frames_after_stop_does_not_restart_the_robot(rig):
    pool, link, captured = rig
    link.set_command(0, 1.5, 0.1)
    settle(pool, link, lambda: pool.robots[0].state == rf.Failsafe.ACTIVE)
    link.stop()
    settle(pool, link, lambda: pool.robots[0].state == rf.Failsafe.STOPPED)
    robot = pool.robots[0]
    before = robot.rejected
    for data in captured:  # the attacker re-sends every byte the host ever sent
        robot.receive(data, pool.clock.now())
    assert robot.state == rf.Failsafe.STOPPED and robot.command == (0.0, 0.0)
    # the first SET_CPG (refused: the robot had just booted), its resend and 3 × broadcast STOP
    assert before == {"unsynced": 1} and len(captured) == 5 and robot.rejected - before == {"stale": 1, "replay": 4}


def attacker_frames(pool, now_ts):
    """What a keyless attacker sends robot 0: forged sender, wrong key, unsigned, broadcast SET_CPG."""
    wrong = Keyring.generate(range(len(pool.robots)))
    go = rf.SetCpg(2.0, 0.3)
    return {
        "sender": rf.encode(rf.Frame(0, 0x77, 1, go, 0, now_ts), wrong.robot(0)),
        "mac": rf.encode(rf.Frame(0, rf.HOST_ID, 2, go, 0, now_ts), wrong.robot(0)),
        "unsigned": sealed(rf.HEADER.pack(1, 0, rf.HOST_ID, 3, rf.MsgType.SET_CPG) + go.pack()),
        "broadcast": rf.encode(rf.Frame(rf.BROADCAST_ID, rf.HOST_ID, 4, go, 0, now_ts), wrong.broadcast),
    }


def test_forged_sender_wrong_key_unsigned_and_broadcast_commands_are_rejected_and_counted():
    pool = SimulatedPool(seed=0)
    for reason, data in attacker_frames(pool, 10**12).items():
        for robot in pool.robots:
            robot.receive(data, 0.0)
            assert robot.state == rf.Failsafe.IDLE and robot.command == (0.0, 0.0), reason
    robot0 = pool.robots[0]
    assert robot0.rejected == {"sender": 1, "mac": 1, "unsigned": 1, "broadcast": 1}
    assert pool.robots[1].rejected == {"unsigned": 1, "broadcast": 1}  # unicast to robot 0 is not robot 1's
    assert pool.robots[1].guard.not_mine == 2


def host_frame(keys, ts, msg, echo=0, dst=0):
    """A genuine host frame to robot `dst`, timestamp `ts`, echoing `echo`."""
    return rf.encode(rf.Frame(dst, rf.HOST_ID, ts & 0xFFFF, msg, 0, ts, echo), keys.robot(dst))


def challenge(reply):
    """The timestamp of the telemetry `reply` (bytes) the robot sent: what the host's next frame echoes."""
    return rf.decode(reply).timestamp


def test_stale_frames_are_rejected():
    pool = SimulatedPool(seed=0)
    robot = pool.robots[0]
    reply = robot.receive(host_frame(pool.keys, 100, rf.SetCpg(1.0, 0.0)), 0.0)  # just booted: answered, not acted on
    robot.receive(host_frame(pool.keys, 200, rf.Stop(), echo=challenge(reply)), 0.0)
    robot.receive(host_frame(pool.keys, 150, rf.SetCpg(1.0, 0.0)), 0.0)  # right key, older than the last accepted
    assert robot.state == rf.Failsafe.STOPPED and robot.rejected == {"unsynced": 1, "stale": 1}


def test_failsafe_trips_on_schedule_while_a_keyless_attacker_transmits(rig):
    """The host goes silent; an attacker sends forged, unsigned, broadcast and replayed SET_CPGs at 5 Hz."""
    pool, link, captured = rig
    link.set_command(0, 1.5, 0.0)
    settle(pool, link, lambda: pool.robots[0].state == rf.Failsafe.ACTIVE)
    robot = pool.robots[0]
    t_last = robot.last_command_time
    link.stop(0, repeats=0)  # the host stops repeating (crashed), sending nothing more
    attacks = list(attacker_frames(pool, 2**47).values()) + captured
    k = 0
    while robot.state == rf.Failsafe.ACTIVE:
        if round(pool.clock.now() / STEP) % 4 == 0:  # every 0.2 s
            robot.receive(attacks[k % len(attacks)], pool.clock.now())
            k += 1
        tripped_at = pool.clock.now()
        pool.step(STEP)
        assert tripped_at - t_last <= robot.failsafe_timeout + STEP
    assert robot.state == rf.Failsafe.TRIPPED and k >= 4
    assert robot.failsafe_timeout - 1e-9 <= tripped_at - t_last <= robot.failsafe_timeout + STEP
    assert sum(robot.rejected.values()) >= k


def test_host_rejects_forged_and_replayed_telemetry(rig):
    pool, link, captured = rig
    link.heartbeat(1)
    settle(pool, link, lambda: 1 in link.telemetry)

    def admitted(data):
        return [f.src for f in link.decoder.feed(data) if link.guard.admit(f, link.host_ticks())]
    heartbeat = rf.decode(captured[-1])
    genuine = pool.robots[1].telemetry(heartbeat, pool.clock.now())  # a new answer, then the same bytes again
    assert admitted(genuine) == [1] and admitted(genuine) == []
    forged = rf.encode(rf.Frame(rf.HOST_ID, 1, 9, rf.Telemetry(3.0, 0, 0, rf.Failsafe.ACTIVE, 8.0), 0, 2**40,
                                heartbeat.timestamp), bytes(32))
    unknown = rf.encode(rf.Frame(rf.HOST_ID, 0x77, 9, rf.Telemetry(3.0, 0, 0, rf.Failsafe.ACTIVE, 8.0), 0, 2**40,
                                 heartbeat.timestamp), bytes(32))
    assert admitted(forged + unknown) == []
    assert link.rejected["replay"] == 1 and link.rejected["mac"] == 1 and link.rejected["sender"] == 1


class CountingStore(dict):
    writes = 0

    def __setitem__(self, name, value):
        self.writes += 1
        super().__setitem__(name, value)


def test_reserved_blocks_bound_storage_writes(tmp_path):
    store = CountingStore()
    source = TimestampSource(store, wall=None, reserve=100)
    assert [source.next() for _ in range(1000)] == list(range(1, 1001)) and store.writes == 10
    file = FileStore(tmp_path / "state.json")
    file.update(store)
    file["tx"] = store["tx"]  # written through to the file
    assert TimestampSource(FileStore(tmp_path / "state.json"), wall=None).next() > 1000


def test_key_files_round_trip_and_never_show_a_key(tmp_path, caplog):
    keys = Keyring.generate(range(3))
    with caplog.at_level(logging.DEBUG):
        paths = keys.save(tmp_path / "k")
        loaded = Keyring.load(tmp_path / "k")
    assert [loaded.robot(i) for i in range(3)] == [keys.robot(i) for i in range(3)]
    assert loaded.broadcast == keys.broadcast
    assert all(p.stat().st_mode & 0o777 == 0o600 for p in paths) and (tmp_path / "k").stat().st_mode & 0o777 == 0o700
    text = repr(keys) + str(keys) + caplog.text
    assert not any(k.hex() in text or repr(k) in text for k in [keys.broadcast, *map(keys.robot, range(3))])
    damaged = bytearray(paths[0].read_bytes())
    damaged[10] ^= 1
    with pytest.raises(KeyFileError, match="CRC"):
        parse_key_file(bytes(damaged))


def test_guard_window_is_per_link():
    keys = Keyring.generate([0])
    guard = FrameGuard(0, keys.only(0))
    guard.sent(rf.Frame(rf.HOST_ID, 0, 0, rf.Telemetry(0, 0, 0, rf.Failsafe.IDLE, 7.4), 0, 1), 0)
    frame = lambda link, ts: dataclasses.replace(f := rf.Frame(0, rf.HOST_ID, 0, rf.Stop(), link, ts, 1),  # noqa: E731
                                                 mac=rf.frame_mac(keys.robot(0), f))
    assert guard.admit(frame(0, 50), 0) and guard.admit(frame(1, 10), 0) and not guard.admit(frame(1, 10), 0)
    assert guard.rejected == {"replay": 1}

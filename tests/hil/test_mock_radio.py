"""The mock radio end to end: host SerialLink → pty → fault channels → simulated firmware → pool world."""

import time

import numpy as np
import pytest

from sharkswarm.comms import frame as rf
from sharkswarm.hil.firmware import SimulatedPool
from sharkswarm.hil.radio import FaultModel, MockRadio
from sharkswarm.comms.serial_link import SerialLink

STEP = 0.05  # s per pool step


@pytest.fixture
def rig(request):
    """(pool, radio, link) on a manual clock, the host's timestamps on it too; the link is polled by
    hand and repeats no commands (its repetition runs on the wall clock)."""
    faults = getattr(request, "param", FaultModel())
    pool = SimulatedPool(seed=3)
    radio = MockRadio(pool, faults, seed=1)
    link = SerialLink(radio.port, pool.keys, repeat_period=float("inf"), wall=pool.host_wall)
    yield pool, radio, link
    link.close()
    radio.close()


def drain(link, pool, steps=2):
    frames = []
    for _ in range(steps):
        pool.step(STEP)
        frames += link.poll()
    return frames


def drain_until(link, pool, done, timeout=5.0):
    """Step and poll until done(): a pty hands bytes over asynchronously, so on a loaded
    machine a reply can miss a fixed number of steps."""
    deadline = time.monotonic() + timeout
    while not done():
        assert time.monotonic() < deadline, "the mock radio did not deliver in time"
        drain(link, pool, 1)


def reports(link, robot, state=rf.Failsafe.ACTIVE):
    """Whether the latest telemetry of `robot` reports `state`."""
    return robot in link.telemetry and link.telemetry[robot].telemetry.failsafe == state


def commanded(link, pool, robot, omega, offset):
    """Set a command and run until the robot reports it applied: after a boot its first frame is
    answered with a challenge, which the host's resend echoes (docs/rf-protocol.md, "Freshness")."""
    link.set_command(robot, omega, offset)
    drain_until(link, pool, lambda: reports(link, robot))


def test_command_reaches_the_robot_and_telemetry_comes_back(rig):
    pool, radio, link = rig
    commanded(link, pool, 1, 1.5, -0.2)
    assert pool.robots[1].command == (1.5, -0.2)
    assert pool.robots[0].command == (0.0, 0.0)
    t = link.telemetry[1].telemetry
    assert (t.omega, t.offset, t.failsafe) == (1.5, -0.2, rf.Failsafe.ACTIVE)
    assert pool.world.state.speed[0, 1] > 0 and pool.world.state.speed[0, 0] == 0


def test_firmware_clamps_to_the_motion_profile(rig):
    pool, radio, link = rig
    commanded(link, pool, 0, 9.0, 3.0)
    prof = pool.world.config.pursuer_profile
    assert pool.robots[0].command == (prof.max_frequency, prof.max_offset)


def test_broadcast_stop_stops_every_robot_without_replies(rig):
    pool, radio, link = rig
    for i in range(len(pool.robots)):
        link.set_command(i, 1.0, 0.1)
    drain_until(link, pool, lambda: all(reports(link, i) for i in range(len(pool.robots))))  # every reply is in
    link.telemetry.clear()
    link.stop()
    drain_until(link, pool, lambda: all(fw.state == rf.Failsafe.STOPPED for fw in pool.robots))
    drain(link, pool, 4)  # time for any (wrong) reply to come back
    assert all(fw.command == (0.0, 0.0) for fw in pool.robots)
    assert link.telemetry == {}


def test_cut_link_stops_the_robot_within_the_failsafe_time(rig):
    pool, radio, link = rig
    commanded(link, pool, 0, 2.0, 0.0)
    t_last = pool.robots[0].last_command_time
    radio.cut()
    timeout = pool.robots[0].failsafe_timeout
    while pool.robots[0].command != (0.0, 0.0):
        stopped_at = pool.clock.now()  # the step's commands are applied from here on
        link.poll()
        pool.step(STEP)
        assert stopped_at - t_last <= timeout + STEP
    assert pool.robots[0].state == rf.Failsafe.TRIPPED
    assert timeout - 1e-9 <= stopped_at - t_last <= timeout + STEP
    for _ in range(40):  # the robot coasts to a halt
        pool.step(STEP)
    assert pool.world.state.speed[0, 0] < 0.01


def test_heartbeats_do_not_feed_the_failsafe(rig):
    pool, radio, link = rig
    commanded(link, pool, 2, 1.0, 0.0)
    link.stop(2, repeats=0)  # stop repeating without sending STOP
    for _ in range(25):
        link.heartbeat(2)
        drain(link, pool, 1)
    assert pool.robots[2].state == rf.Failsafe.TRIPPED
    assert link.telemetry[2].telemetry.failsafe == rf.Failsafe.TRIPPED


@pytest.mark.parametrize("rig", [FaultModel(latency=0.05)], indirect=True)
def test_latency_delays_the_command(rig):
    """A fresh robot acts on the host's second frame: the first, 0.05 s down, gets a challenge, 0.05 s up,
    which the resend echoes, 0.05 s down (a round trip within the 0.25 s echo window)."""
    pool, radio, link = rig
    link.set_command(0, 1.0, 0.0)
    drain_until(link, pool, lambda: pool.robots[0].state == rf.Failsafe.ACTIVE)
    assert pool.robots[0].last_command_time >= 3 * 0.05 - 1e-9
    assert set(pool.robots[0].guard.rejected) == {"unsynced"}


def test_no_corrupted_command_is_applied_at_one_percent_ber():
    sent, applied = {}, []
    pool = SimulatedPool(seed=0, on_command=lambda robot, seq, w, b: applied.append((robot, seq, w, b)))
    radio = MockRadio(pool, FaultModel(bit_error_rate=0.01), FaultModel(), seed=7)  # clean uplink: the robots sync
    rng = np.random.default_rng(0)
    with SerialLink(radio.port, pool.keys, wall=pool.host_wall) as link:
        for k in range(3000):
            robot = k % len(pool.robots)
            w, b = round(rng.uniform(0, 2), 3), round(rng.uniform(-0.5, 0.5), 3)
            seq = link.send(robot, rf.SetCpg(w, b))
            sent[(robot, seq)] = (w, b)
            if k % 50 == 49:
                drain(link, pool, 1)
    assert radio.down[0].corrupted > 100  # the channel really corrupted frames
    # about 0.99^280 ≈ 6 % of the 35-byte signed frames arrive intact (a robot's first is its challenge)
    assert 120 < len(applied) < 250
    assert all(sent[(robot, seq)] == (w, b) for robot, seq, w, b in applied)


@pytest.mark.parametrize("faults, expect", [(FaultModel(drop_rate=0.3), 0.3),
                                            (FaultModel(burst_rate=0.05, burst_length=6.0), 0.05 * 6 / (1 + 0.05 * 5))])
def test_fault_channel_loss_rates(faults, expect):
    pool = SimulatedPool()
    radio = MockRadio(pool, faults, seed=2)
    channel = radio.down[0]
    lost = sum(channel.transmit(b"x\x00") is None for _ in range(20000))
    radio.close()
    assert lost / 20000 == pytest.approx(expect, abs=0.03)


def test_pool_and_link_run_in_real_time():
    pool = SimulatedPool(seed=1)
    radio = MockRadio(pool)
    pool.start(period=0.005)
    try:
        with SerialLink(radio.port, pool.keys).start() as link:
            link.set_command(0, 1.0, 0.2)
            deadline = time.monotonic() + 5.0
            while not reports(link, 0) and time.monotonic() < deadline:  # the first reply is a challenge
                time.sleep(0.01)
            assert reports(link, 0)
            with pool.lock:
                assert pool.robots[0].command == (1.0, 0.2)
    finally:
        pool.stop()
        radio.close()


@pytest.mark.parametrize("field, value", [("drop_rate", 1.5), ("bit_error_rate", -0.1), ("burst_rate", "often"),
                                         ("burst_length", 0.5), ("latency", -0.01), ("latency", float("inf"))])
def test_a_bad_fault_model_field_is_refused_naming_it(field, value):
    with pytest.raises(ValueError, match=f"^fault model.{field}: "):
        FaultModel(**{field: value})
    assert FaultModel(drop_rate=1, burst_length=1).drop_rate == 1.0  # the bounds are inside

"""Freshness across reboots and restarts, and the bound on a frame's age (docs/rf-protocol.md, "Freshness").

Host SerialLink → mock radio → simulated firmware, on an injected (manual) clock that the host's
timestamps and repeats run on too, and in real time. An attacker records every byte on the air
(`Air`); a man in the middle in front of robot 0 holds, drops and releases genuine frames.
"""

import threading

import pytest

from sharkswarm.comms import frame as rf
from sharkswarm.hil.firmware import SimulatedPool
from sharkswarm.hil.radio import MockRadio
from sharkswarm.comms.serial_link import SerialLink
from sharkswarm.comms.signing import ECHO_WINDOW, TICKS_PER_S

STEP = 0.01  # s of injected clock per pool step
REPEAT = 0.1  # s: the host's command repeat period
BOUND = 1.5  # s: a robot stops at most this long after the host's STOP, whatever is done to its frames


class Air:
    """Every byte the host sent (`down`) and received (`up`), as an attacker's receiver records them."""

    def __init__(self, link: SerialLink):
        self.down: list[bytes] = []
        self.up: list[bytes] = []
        link._ensure_open()
        port = link._port
        write, read = port.write, port.read
        port.write = lambda data: (self.down.append(bytes(data)), write(data))[1]
        port.read = lambda n: (data := read(n), self.up.append(bytes(data)))[0]


class ProgressiveDelay:
    """A man in the middle in front of robot 0 (MockRadio.mitm): from `start` on he withholds every frame
    and drops the STOPs; every `period` s he releases the newest frame held at least `delay` s, the delay
    growing by `growth` at each release."""

    def __init__(self, start: float, period: float, delay: float, growth: float):
        self.start, self.period, self.delay, self.growth = start, period, delay, growth
        self.held: list[tuple[float, bytes]] = []
        self.next_release = start
        self.released = 0

    def __call__(self, now: float, robot: int, packets: list[bytes]) -> list[bytes]:
        if robot != 0 or now < self.start:
            return packets
        for p in packets:
            frames = rf.StreamDecoder().feed(p)
            if frames and not isinstance(frames[0].msg, rf.Stop):
                self.held.append((now, p))
        if now < self.next_release:
            return []
        self.next_release += self.period
        ripe = [k for k, (at, _) in enumerate(self.held) if at <= now - self.delay]
        self.delay += self.growth
        if not ripe:
            return []
        release = self.held[ripe[-1]][1]
        del self.held[:ripe[-1] + 1]
        self.released += 1
        return [release]


@pytest.fixture
def rig(tmp_path):
    """(pool, radio, host): a manual-clock pool; host() opens a SerialLink on that clock with the pool's
    keys and a persistent host state, as `shark-runtime` does (a second call is a restarted host)."""
    pool = SimulatedPool(seed=0)
    radio = MockRadio(pool, seed=1)
    links = []

    def host():
        links.append(SerialLink(radio.port, pool.keys, repeat_period=REPEAT, read_timeout=0.001,
                                state_path=tmp_path / "host-rf.json", wall=pool.host_wall, monotonic=pool.clock.now))
        return links[-1]
    yield pool, radio, host
    for link in links:
        link.close()
    radio.close()


def run(pool, link, until=lambda: False, limit=5.0):
    """Step the pool and poll the host until `until()` or for `limit` s; the injected time it took (s).
    The pty hands bytes over asynchronously: on a loaded machine a step may pass before they arrive."""
    t0 = pool.clock.now()
    while not until():
        if pool.clock.now() - t0 >= limit - 1e-9:
            return None
        pool.step(STEP)
        link.poll()
    return pool.clock.now() - t0


def active(robot):
    return robot.state == rf.Failsafe.ACTIVE


def commanding(pool, link, seconds):
    """Robot 0 commanded through `link` until it acts, then for `seconds` more: (robot, what the air recorded)."""
    air = Air(link)
    link.set_command(0, 1.5, 0.1)
    assert run(pool, link, lambda: active(pool.robots[0])) is not None
    run(pool, link, limit=seconds)
    return pool.robots[0], air


def refused(robot, data: bytes, now: float) -> bool:
    """Whether the robot refuses every frame in `data` (each is counted as rejected)."""
    before = robot.rejected.total()
    robot.receive(data, now)
    return robot.rejected.total() - before == len(rf.StreamDecoder().feed(data))


def test_a_rebooted_robot_takes_the_next_command_at_once_and_no_frame_from_before(rig):
    pool, radio, host = rig
    link = host()
    robot, air = commanding(pool, link, 1.0)  # a second of 10 Hz commands
    before = b"".join(air.down)
    robot.reboot()  # a brown-out: RAM lost, the tail still
    assert refused(robot, before, pool.clock.now()) and refused(robot, before, pool.clock.now())  # replayed at once
    assert robot.state == rf.Failsafe.IDLE and robot.rejected.keys() == {"unsynced"}
    back = run(pool, link, lambda: active(robot))
    # the host's next repeat is refused and answered, and resent at once echoing the answer
    assert back is not None and back <= 1.0 and back <= REPEAT + 10 * STEP
    assert refused(robot, before, pool.clock.now()) and active(robot)  # after the resync: older than the first
    assert robot.rejected.keys() == {"unsynced", "stale"}


def test_a_restarted_host_takes_the_telemetry_of_a_robot_that_did_not_reboot(rig):
    pool, radio, host = rig
    first = host()
    robot, air = commanding(pool, first, 0.5)
    first.close()  # shark-runtime restarts; the robot runs on, its telemetry counter far below one block
    assert 0 < robot.tx_clock.last < 1 << 16
    pool.step(0.2)
    second = host()
    old_up, old_down = b"".join(air.up), b"".join(air.down)
    n_up = len(rf.StreamDecoder().feed(old_up))

    def admitted(data):
        return [f for f in second.decoder.feed(data) if second.guard.admit(f, second.host_ticks())]
    assert n_up > 3 and admitted(old_up) == [] and second.guard.rejected == {"late": n_up}  # answers to its predecessor
    second.set_command(0, 1.0, 0.0)
    took = run(pool, second, lambda: 0 in second.telemetry and second.telemetry[0].telemetry.omega == 1.0)
    assert took is not None and took <= 1.0 and took <= REPEAT + 10 * STEP  # one round trip, a repeat period of margin on a loaded machine
    assert robot.rejected == {"unsynced": 1}  # only the very first frame after boot: the new host's are fresh
    assert admitted(old_up) == [] and second.guard.rejected == {"late": n_up, "stale": n_up}
    assert refused(robot, old_down, pool.clock.now()) and robot.command == (1.0, 0.0)


@pytest.mark.parametrize("from_boot, period, delay, growth", [
    (False, 0.9, 0.1, 0.1),  # one held frame every 0.9 s, each later than the one before
    (False, 0.45, 0.05, 0.05),
    (False, STEP, 0.45, 0.0),  # a constant delay just inside the age bound
    (True, STEP, 0.15, 0.0),  # every frame delayed from boot: the echo syncs the robot's clock 0.15 s behind
])
def test_delayed_genuine_frames_with_stop_dropped_stop_the_robot_within_the_bound(rig, from_boot, period, delay,
                                                                                  growth):
    pool, radio, host = rig
    link = host()
    radio.mitm = mitm = ProgressiveDelay(0.0 if from_boot else 0.5, period, delay, growth)
    robot, _ = commanding(pool, link, 3.0)  # the attack, while the host commands at 10 Hz
    t_stop = pool.clock.now()
    link.stop()  # broadcast STOP × 3: dropped
    last_active = t_stop
    while pool.clock.now() < t_stop + 3.0:
        if active(robot):
            last_active = pool.clock.now() + STEP  # commands are applied for the whole step
        pool.step(STEP)
        link.poll()
    stopped_after = last_active - t_stop
    assert mitm.released > 3 and robot.command == (0.0, 0.0)
    assert stopped_after <= BOUND
    assert stopped_after <= robot.failsafe_timeout + ECHO_WINDOW / TICKS_PER_S + 2 * STEP  # (the figure)


@pytest.mark.slow
def test_in_real_time_delayed_frames_with_stop_dropped_stop_the_robot_within_the_bound():
    """The mock in real time (wall clock, host thread, pool thread), the man in the middle of the issue."""
    pool = SimulatedPool(seed=0)
    radio = MockRadio(pool)
    robot = pool.robots[0]
    commanded, window = threading.Event(), {"stop": None, "last_active": None}

    def probe(now):  # on the pool thread, after the radio, before the failsafe tick
        if active(robot):
            commanded.set()
            if window["stop"] is not None:
                window["last_active"] = now
    pool.attach(probe)
    pool.start(period=0.005)
    try:
        with SerialLink(radio.port, pool.keys, repeat_period=REPEAT).start() as link:
            link.set_command(0, 1.5, 0.1)
            assert commanded.wait(5.0)
            radio.mitm = mitm = ProgressiveDelay(pool.clock.now(), 0.9, 0.1, 0.1)
            threading.Event().wait(3.0)  # the attack, while the host commands at 10 Hz
            window["stop"] = pool.clock.now()
            link.stop()
            threading.Event().wait(3.0)
    finally:
        pool.stop()
        radio.close()
    last = window["last_active"]
    stopped_after = 0.0 if last is None else last - window["stop"] + 0.005
    assert mitm.released >= 3 and robot.command == (0.0, 0.0)
    assert stopped_after <= BOUND

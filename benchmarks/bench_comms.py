"""Comms benchmarks: bus track latency, frame codec cost, pty serial round trip, 1 % BER count.

    python benchmarks/bench_comms.py [--bus-seconds 20] [--ber-frames 100000] [--bus-only]
    python benchmarks/bench_comms.py --bus-trace ROUNDS [--bus-seconds 30] [--bus-rate 30]
    python benchmarks/bench_comms.py --send

`--send`: bytes per signed frame and the frame → serial-write latency (SerialLink.send to a
pty, as to the mock radio: sign, encode, write).

Prints one JSON object with every figure (results go into docs/benchmarks.md, "## Comms").
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import platform
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import timeit
import tty

import numpy as np
import zenoh

from sharkswarm.comms import frame as rf
from sharkswarm.comms import schemas
from sharkswarm.comms.bus import Bus, BusConfig, Keys
from sharkswarm.hil.firmware import SimulatedPool
from sharkswarm.hil.radio import FaultModel, MockRadio
from sharkswarm.comms.serial_link import SerialLink
from sharkswarm.comms.signing import Keyring
from sharkswarm.sim.world import WorldConfig

def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _percentiles(samples_s: list[float]) -> dict:
    a = np.asarray(samples_s) * 1e3
    return {"n": int(a.size), "p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max())}


# Layers of the bus trace (--bus-trace), each adding one part of the bus to raw zenoh-python:
#   raw      zenoh.open(BusConfig.zenoh_config()), a declared publisher (DROP, express) and a
#            plain subscriber callback; the payload is the encoded Tracks, its stamp read with struct
#            (the publisher process also holds an idle Bus, connected to the same subscriber);
#   session  the same bytes through a Bus: its liveliness token, Bus.put (lock, publisher lookup)
#            and a plain callback on the bus's session;
#   bus      Bus.publish(Tracks) → encode, Bus.on_tracks → validated decode → the callback;
#   stages   the bus, stamped between its steps: encode | Bus.put | Zenoh, from put() to the
#            subscriber's callback | Bus.subscribe's handler (payload copy, decode, Receiver).
LAYERS = ("raw", "session", "bus", "stages")
STAGES = ("encode", "put", "zenoh", "handler")


def bench_bus(seconds: float, low_latency: bool, rate: float = 30.0, robots: int = 6, layer: str = "bus") -> dict:
    """Tracks of `robots` robots at `rate` Hz from this process to a subscriber process over
    loopback TCP: latency from the stamp (taken just before publishing) to the subscriber's
    callback (perf_counter is system-wide), and how long the publishing call took.
    low_latency: BusConfig.low_latency of both nodes (Zenoh's low-latency transport or its batching one)."""
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    sub = subprocess.Popen([sys.executable, __file__, "--bus-subscriber", endpoint, "--layer", layer,
                            *(["--batched"] * (not low_latency))],
                           stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    config = BusConfig(pool="bench", connect=(endpoint,), low_latency=low_latency)
    poses = tuple(schemas.RobotPose(i, 0.1 * i, -0.1 * i, 0.5, 0.05, 0.0) for i in range(robots))
    n = int(seconds * rate)
    put_s, stages = [], []
    try:
        assert sub.stdout.readline().strip() == "up"
        with Bus(config, "publisher") as bus:
            if layer == "raw":
                session = zenoh.open(config.zenoh_config())
                pub = session.declare_publisher(bus.keys.tracks, congestion_control=zenoh.CongestionControl.DROP,
                                                express=True)
            time.sleep(1.0)  # routes up
            start = time.perf_counter()
            for k in range(n):
                time.sleep(max(0.0, start + k / rate - time.perf_counter()))
                stamp = time.perf_counter()
                if layer == "bus":
                    bus.publish(schemas.Tracks(stamp, k, poses))
                else:
                    payload = schemas.encode(schemas.Tracks(stamp, k, poses))
                    encoded = time.perf_counter()
                    pub.put(payload) if layer == "raw" else bus.put(bus.keys.tracks, payload)
                    stages.append((encoded - stamp, time.perf_counter() - encoded))
                put_s.append(time.perf_counter() - stamp)
            time.sleep(0.3)
            if layer == "raw":
                pub.undeclare()
                session.close()
            out, _ = sub.communicate("\n", timeout=30)
    finally:
        sub.kill()
        sub.wait()
    latencies = json.loads(out.strip().splitlines()[-1])
    if layer == "stages":  # the subscriber sent (frame, stamp → callback, callback → handler done)
        sub_side = np.asarray(latencies)
        pub_side = np.asarray(stages)[sub_side[:, 0].astype(int)]
        latencies = list(sub_side[:, 1:].sum(axis=1))
        segments = [pub_side[:, 0], pub_side[:, 1], sub_side[:, 1] - pub_side.sum(axis=1), sub_side[:, 2]]
    result = _percentiles(latencies)
    if layer == "stages":
        result["stage_p50_ms"] = {name: float(np.median(x) * 1e3) for name, x in zip(STAGES, segments)}
    result.update(layer=layer, low_latency=low_latency, sent=n, publish_call_p50_ms=float(np.median(put_s) * 1e3),
                  payload_bytes=len(schemas.encode(schemas.Tracks(0.0, 0, poses))), rate_hz=rate, robots=robots)
    return result


def bus_subscriber(endpoint: str, low_latency: bool, layer: str) -> None:
    """The subscriber process of bench_bus: records latencies until a line arrives on stdin."""
    latencies = []
    config = BusConfig(pool="bench", listen=(endpoint,), low_latency=low_latency)

    def on_sample(sample: zenoh.Sample) -> None:  # a Tracks payload: the header, then the stamp
        stamp = struct.unpack_from("<d", sample.payload.to_bytes(), schemas.HEADER.size)[0]
        latencies.append(time.perf_counter() - stamp)
    if layer == "raw":
        session = zenoh.open(config.zenoh_config())
        session.declare_subscriber(Keys.of(config).tracks, on_sample)
        print("up", flush=True)
        sys.stdin.readline()
        session.close()
    else:
        with Bus(config, "subscriber") as bus:
            if layer == "session":
                bus.session.declare_subscriber(bus.keys.tracks, on_sample)
            elif layer == "stages":  # Bus.subscribe's handler, stamped on entry
                entered = []
                receiver = schemas.Receiver(schemas.Tracks, lambda msg: latencies.append(
                    (msg.frame, entered[-1] - msg.stamp, time.perf_counter() - entered[-1])))

                def handler(sample: zenoh.Sample) -> None:
                    entered.append(time.perf_counter())
                    receiver(sample.payload.to_bytes(), str(sample.key_expr))
                bus.session.declare_subscriber(bus.keys.tracks, handler)
            else:
                bus.on_tracks(lambda msg: latencies.append(time.perf_counter() - msg.stamp))
            print("up", flush=True)
            sys.stdin.readline()
    print(json.dumps(latencies))


def bench_bus_trace(seconds: float, rounds: int, rate: float) -> dict:
    """The layers of LAYERS in alternation, `rounds` times each, low-latency transport."""
    runs = [bench_bus(seconds, True, rate=rate, layer=layer) for _ in range(rounds) for layer in LAYERS]
    return {layer: [r for r in runs if r["layer"] == layer] for layer in LAYERS}


def bench_liveliness(how: str, trials: int = 5) -> dict:
    """Time from a node's death to on_leave: "kill" (SIGKILL: its sockets close) or "freeze"
    (SIGSTOP: a hung node or a pulled cable, found by the link lease)."""
    code = ("import sys,time\nfrom sharkswarm.comms.bus import Bus, BusConfig\n"
            "bus = Bus(BusConfig(connect=(sys.argv[1],)), 'doomed'); print('up', flush=True); time.sleep(60)\n")
    delays = []
    for _ in range(trials):
        endpoint = f"tcp/127.0.0.1:{_free_port()}"
        left, joined = threading.Event(), threading.Event()
        with Bus(BusConfig(listen=(endpoint,)), "monitor") as mon:
            mon.watch_nodes(lambda n: n == "doomed" and joined.set(), lambda n: n == "doomed" and left.set())
            proc = subprocess.Popen([sys.executable, "-c", code, endpoint], stdout=subprocess.PIPE, text=True)
            proc.stdout.readline()
            joined.wait(10.0)
            t0 = time.monotonic()
            proc.send_signal(signal.SIGKILL if how == "kill" else signal.SIGSTOP)
            left.wait(5.0)
            delays.append(time.monotonic() - t0)
            proc.kill()
            proc.wait()
    return _percentiles(delays)


def bench_codec(number: int = 20000) -> dict:
    """Sign + encode and decode + verify of one frame (SET_CPG and TELEMETRY), µs per frame."""
    out = {}
    key = bytes(range(32))
    for name, msg in (("set_cpg", rf.SetCpg(1.234, -0.321)),
                      ("telemetry", rf.Telemetry(1.234, -0.321, 77, rf.Failsafe.ACTIVE, 7.4))):
        f = rf.Frame(3, rf.HOST_ID, 1234, msg, 0, 123_456_789_012)
        wire = rf.encode(f, key)
        enc = min(timeit.repeat(lambda: rf.encode(f, key), number=number, repeat=3)) / number
        dec = min(timeit.repeat(lambda: rf.mac_matches(key, rf.decode(wire)), number=number, repeat=3)) / number
        out[name] = {"encode_us": enc * 1e6, "decode_verify_us": dec * 1e6, "wire_bytes": len(wire)}
    bus = schemas.Tracks(0.0, 0, tuple(schemas.RobotPose(i, 0.1, 0.2, 0.3) for i in range(6)))
    payload = schemas.encode(bus)
    t = min(timeit.repeat(lambda: schemas.decode(schemas.encode(bus), schemas.Tracks), number=number, repeat=3))
    out["bus_tracks_6"] = {"encode_decode_us": t / number * 1e6, "payload_bytes": len(payload)}
    return out


def _send_latency(link, msg, n: int, drain: int) -> dict:
    """SerialLink.send to a pty: from the call to the port write's return (the far end drained every 50)."""
    times = []
    for k in range(n):
        t0 = time.perf_counter()
        link.send(3, msg)
        times.append(time.perf_counter() - t0)
        if k % 50 == 49:
            try:
                while os.read(drain, 65536):
                    pass
            except BlockingIOError:
                pass
    a = np.asarray(times) * 1e6
    return {"n": n, "p50_us": float(np.percentile(a, 50)), "p99_us": float(np.percentile(a, 99))}


def _pty() -> tuple[int, str]:
    master, slave = os.openpty()
    tty.setraw(slave)
    name = os.ttyname(slave)
    os.close(slave)
    os.set_blocking(master, False)
    return master, name


def bench_send(n: int = 20000, rounds: int = 5) -> dict:
    """Bytes per signed frame of each type and the SET_CPG frame → serial-write latency (sign, encode, write)."""
    examples = {"SET_CPG": rf.SetCpg(1.234, -0.321), "STOP": rf.Stop(), "HEARTBEAT": rf.Heartbeat(),
                "TELEMETRY": rf.Telemetry(1.2, -0.3, 7, rf.Failsafe.ACTIVE, 7.4)}
    key = bytes(range(32))
    sizes = {name: len(rf.encode(rf.Frame(3, rf.HOST_ID, 1234, msg, 0, 1 << 40), key)) for name, msg in examples.items()}
    master, port = _pty()
    try:
        with SerialLink(port, Keyring.generate(range(8))) as link:
            link._ensure_open()
            latency = [_send_latency(link, rf.SetCpg(1.234, -0.321), n, master) for _ in range(rounds)]
    finally:
        os.close(master)
    return {"wire_bytes": sizes, "set_cpg_send_to_pty": latency,
            "median_p50_us": float(np.median([r["p50_us"] for r in latency]))}


def bench_serial_round_trip(n: int = 2000) -> dict:
    """HEARTBEAT → TELEMETRY through the pty with the simulated pool running in real time (1 ms service period)."""
    pool = SimulatedPool(WorldConfig(n_pursuers=2))
    radio = MockRadio(pool)
    pool.start(period=0.001)
    rtts = []
    try:
        with SerialLink(radio.port, pool.keys) as link:
            for _ in range(n):
                t0 = time.perf_counter()
                link.heartbeat(1)
                while True:
                    if any(isinstance(f.msg, rf.Telemetry) for f in link.poll()):
                        break
                    if time.perf_counter() - t0 > 1.0:
                        break
                rtts.append(time.perf_counter() - t0)
    finally:
        pool.stop()
        radio.close()
    return _percentiles(rtts)


def bench_ber(frames: int, ber: float = 0.01) -> dict:
    """Send `frames` SET_CPG frames through the mock radio at `ber`; count what every robot applied."""
    sent, applied = {}, []
    pool = SimulatedPool(WorldConfig(n_pursuers=2),
                         on_command=lambda robot, seq, w, b: applied.append((robot, seq, w, b)))
    radio = MockRadio(pool, FaultModel(bit_error_rate=ber), seed=11)
    rng = np.random.default_rng(5)
    robots = len(pool.robots)
    n_applied = wrong = 0
    with SerialLink(radio.port, pool.keys, wall=pool.host_wall) as link:
        for k in range(frames):
            robot = k % robots
            w, b = round(float(rng.uniform(0, 2)), 3), round(float(rng.uniform(-0.5, 0.5)), 3)
            sent[(robot, link.send(robot, rf.SetCpg(w, b)))] = (w, b)
            if k % 50 == 49 or k == frames - 1:  # deliver; sequence numbers are unique within a batch
                pool.step(0.05)
                link.poll()
                n_applied += len(applied)
                wrong += sum(sent.get((robot, seq)) != (w, b) for robot, seq, w, b in applied)
                sent.clear()
                applied.clear()
    radio.close()
    rejected = sum((fw.rejected for fw in pool.robots), start=collections.Counter())
    return {"frames_sent": frames, "bit_error_rate": ber, "receptions": frames * robots,
            "corrupted_receptions": sum(c.corrupted for c in radio.down), "commands_applied": n_applied,
            "rejected_by_reason": dict(rejected), "corrupted_commands_applied": wrong}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bus-seconds", type=float, default=20.0)
    ap.add_argument("--ber-frames", type=int, default=100_000)
    ap.add_argument("--bus-only", action="store_true", help="only the bus latency (both transports)")
    ap.add_argument("--bus-trace", type=int, metavar="ROUNDS",
                    help="only the bus trace: raw zenoh-python → bus session → full bus, alternated ROUNDS times")
    ap.add_argument("--bus-rate", type=float, default=30.0, help="Tracks per second of the bus trace")
    ap.add_argument("--send", action="store_true", help="only the signed frames' bytes and send latency")
    ap.add_argument("--bus-subscriber", metavar="ENDPOINT", help=argparse.SUPPRESS)
    ap.add_argument("--layer", choices=LAYERS, default="bus", help=argparse.SUPPRESS)
    ap.add_argument("--batched", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.bus_subscriber:
        return bus_subscriber(args.bus_subscriber, low_latency=not args.batched, layer=args.layer)
    result = {"machine": f"{platform.processor() or platform.machine()}, "
              f"{platform.system()} {platform.release()}, Python {platform.python_version()}"}
    if args.send:
        result["send"] = bench_send()
        return print(json.dumps(result, indent=1))
    if args.bus_trace:
        result["bus_trace"] = bench_bus_trace(args.bus_seconds, args.bus_trace, args.bus_rate)
        return print(json.dumps(result, indent=1))
    # The shipped low-latency transport and Zenoh's default batching one, in the same run.
    result["bus_tracks"] = bench_bus(args.bus_seconds, low_latency=True)
    result["bus_tracks_batched"] = bench_bus(args.bus_seconds, low_latency=False)
    if args.bus_only:
        return print(json.dumps(result, indent=1))
    result["codec"] = bench_codec()
    result["serial_round_trip"] = bench_serial_round_trip()
    result["liveliness_kill"] = bench_liveliness("kill")
    result["liveliness_freeze"] = bench_liveliness("freeze")
    result["ber"] = bench_ber(args.ber_frames)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()

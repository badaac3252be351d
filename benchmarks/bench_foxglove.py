"""Control-loop latency with the live Foxglove view on (a client subscribed to every channel) and off.

    python benchmarks/bench_foxglove.py [--pairs 5] [--frames 300] [--pursuers 6] [--paced] [--interleave N]

Alternates runtime/run/bench.py's end-to-end benchmark (frame capture → the last robot's serial
write, every agent stepping on every frame, as fast as the machine allows or `--paced` at the
camera's 20 fps) without and with
`Session.serve_foxglove` in one process, the order swapped every pair. "On": the live server on
a free loopback port and a client in its own process (`--client PORT`, as the Foxglove app is)
that subscribes to every advertised channel before the first frame and counts what it receives
(niced: on the pool computer the operator's Foxglove runs on another machine).
Prints one JSON object: per pair p50/p99 off and on, their p99 ratio, the median ratio, the
messages the client received per topic and the frames the view dropped (docs/benchmarks.md).
`--interleave N` adds, per pair, one run with the client subscribed throughout whose view sends
to it in alternate blocks of N frames (the first 3 frames of each block left out of both): the
same comparison with the machine's load drift cancelled at a few seconds' scale.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import time

import numpy as np

from sharkswarm.runtime.run.bench import bench

STAGE = "serial write (last robot)"


def client(port: int) -> None:
    """Subscribe to every channel of the server at `port`; when it closes (or on SIGTERM) print the
    messages received per topic."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    os.nice(10)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    deadline = time.monotonic() + 30
    while True:
        try:
            ws = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"])
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)
    channels, counts = {}, {}
    with ws:
        while True:  # the server advertises every channel right after serverInfo
            try:
                op = json.loads(ws.recv(timeout=1.0))
            except TimeoutError:
                break
            if op["op"] == "advertise":
                channels.update({c["id"]: c["topic"] for c in op["channels"]})
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": i, "channelId": i} for i in channels]}))
        print(f"subscribed {len(channels)}", flush=True)
        while not stop:
            try:
                message = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except ConnectionClosed:  # the benchmark's run closed the server
                break
            if isinstance(message, bytes) and message[0] == 1:
                topic = channels[int.from_bytes(message[1:5], "little")]
                counts[topic] = counts.get(topic, 0) + 1
    print(json.dumps(counts), flush=True)


class LiveView:
    """`on_session` of runtime.run.bench: serve Foxglove and wait for a subscribed client process."""

    def __init__(self):
        self.proc: subprocess.Popen | None = None
        self.session = None

    def __call__(self, session) -> None:
        self.session = session
        live = session.serve_foxglove(port=0)
        self.proc = subprocess.Popen([sys.executable, __file__, "--client", str(live.port)],
                                     stdout=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        if not line.startswith("subscribed"):
            raise RuntimeError(f"the Foxglove client did not subscribe: {line!r}")
        self.channels = int(line.split()[1])

    def finish(self) -> dict:
        self.proc.send_signal(signal.SIGTERM)
        out, _ = self.proc.communicate(timeout=30)
        return {"channels": self.channels, "received": json.loads(out.strip().splitlines()[-1]),
                "dropped_frames": self.session.foxglove.dropped_frames}


def interleaved(args, view: LiveView) -> dict:
    """One run, the client subscribed throughout; the live view on in odd blocks of `--interleave` frames."""
    n = args.interleave

    def toggle(k: int) -> None:
        if k % n == 0:
            publisher = view.session.foxglove
            (publisher.add_sink if (k // n) % 2 else publisher.remove_sink)(view.session.live)

    r = bench(args.pursuers, args.frames, on_session=view, paced=args.paced, on_frame=toggle)
    out = {}
    for name, on in (("off", 0), ("on", 1)):
        ms = [v for k, v in r["samples"] if (k // n) % 2 == on and k % n >= 3]
        out[name] = {"n": len(ms), "p50": float(np.percentile(ms, 50)), "p99": float(np.percentile(ms, 99))}
    out["p99_ratio"] = out["on"]["p99"] / out["off"]["p99"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=5)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--pursuers", type=int, default=6)
    parser.add_argument("--paced", action="store_true", help="a frame every 1/20 s, as the camera gives them")
    parser.add_argument("--interleave", type=int, default=0, metavar="N",
                        help="also one run per pair switching the view on and off every N frames")
    parser.add_argument("--client", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.client is not None:
        client(args.client)
        return
    pairs = []
    for k in range(args.pairs):
        result = {}
        for on in ((False, True) if k % 2 == 0 else (True, False)):
            view = LiveView() if on else None
            r = bench(args.pursuers, args.frames, on_session=view, paced=args.paced)
            result["on" if on else "off"] = {"p50": r["stages"][STAGE]["p50"], "p99": r["stages"][STAGE]["p99"],
                                             "missed": r["missed"], **(view.finish() if on else {})}
            machine = {k: r[k] for k in ("machine", "python", "robots")}
        result["p99_ratio"] = result["on"]["p99"] / result["off"]["p99"]
        if args.interleave:
            live = LiveView()
            result["interleaved"] = interleaved(args, live)
            live.finish()
        pairs.append(result)
        print(f"pair {k}: p99 off {result['off']['p99']:.2f} ms, on {result['on']['p99']:.2f} ms, "
              f"ratio {result['p99_ratio']:.3f}" + (f"; interleaved ratio {result['interleaved']['p99_ratio']:.3f}"
                                                    if args.interleave else ""), file=sys.stderr, flush=True)
    ratios = [p["p99_ratio"] for p in pairs]
    summary = {"median_p99_ratio": statistics.median(ratios), "max_p99_ratio": max(ratios)}
    if args.interleave:
        summary["median_interleaved_p99_ratio"] = statistics.median(p["interleaved"]["p99_ratio"] for p in pairs)
    print(json.dumps({**machine, "frames": args.frames, "paced": args.paced, "pairs": pairs, **summary}, indent=1))


if __name__ == "__main__":
    main()

"""Control-loop latency with the live Foxglove view on (a client subscribed to every channel) and off.

    python tools/bench_foxglove.py [--pairs 5] [--frames 300] [--pursuers 6]

Alternates runtime/bench.py's end-to-end benchmark (frame capture → the last robot's serial
write, every agent stepping on every frame, as fast as the machine allows) without and with
`Session.serve_foxglove` in one process, the order swapped every pair. "On": the live server on
a free loopback port and a client in its own process (`--client PORT`, as the Foxglove app is)
that subscribes to every advertised channel before the first frame and counts what it receives.
Prints one JSON object: per pair p50/p99 off and on, their p99 ratio, the median ratio, the
messages the client received per topic and the frames the view dropped (docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import json
import signal
import statistics
import subprocess
import sys
import time

from sharkswarm.runtime.bench import bench

STAGE = "serial write (last robot)"


def client(port: int) -> None:
    """Subscribe to every channel of the server at `port`; when it closes (or on SIGTERM) print the
    messages received per topic."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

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
    """`on_session` of runtime.bench: serve Foxglove and wait for a subscribed client process."""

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=5)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--pursuers", type=int, default=6)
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
            r = bench(args.pursuers, args.frames, on_session=view)
            result["on" if on else "off"] = {"p50": r["stages"][STAGE]["p50"], "p99": r["stages"][STAGE]["p99"],
                                             "missed": r["missed"], **(view.finish() if on else {})}
            machine = {k: r[k] for k in ("machine", "python", "date", "robots")}
        result["p99_ratio"] = result["on"]["p99"] / result["off"]["p99"]
        pairs.append(result)
        print(f"pair {k}: p99 off {result['off']['p99']:.2f} ms, on {result['on']['p99']:.2f} ms, "
              f"ratio {result['p99_ratio']:.3f}", file=sys.stderr, flush=True)
    ratios = [p["p99_ratio"] for p in pairs]
    print(json.dumps({**machine, "frames": args.frames, "pairs": pairs, "median_p99_ratio": statistics.median(ratios),
                      "max_p99_ratio": max(ratios)}, indent=1))


if __name__ == "__main__":
    main()

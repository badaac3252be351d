"""Benchmark: per-step latency of the exported policy (docs/benchmarks.md, "Policy step").

onnxruntime with one intra-op thread at batch 1 and 6, beside the torch eager step and the
paper-style cost of recomputing the whole history window (the parallel pass over the last
L + 1 observations) at every step. Prints p50/p99 in microseconds and the ratio.

    python tools/bench_policy_step.py [--policy FILE.pt|FILE.onnx-source] [--steps 2000]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from datetime import date
from pathlib import Path

import numpy as np
import torch

from sharkswarm.models.export import build_card, export_network
from sharkswarm.models.onnx_policy import OnnxPolicy
from sharkswarm.models.policy import PolicyConfig, TeamPolicy, load_policy
from sharkswarm.sim.observation import observation_dim
from sharkswarm.sim.world import WorldConfig


def percentiles(fn, steps: int) -> tuple[float, float]:
    times = []
    for _ in range(steps):
        t0 = time.perf_counter_ns()
        fn()
        times.append(time.perf_counter_ns() - t0)
    times = np.array(times[steps // 10:]) / 1e3  # drop warm-up, µs
    return float(np.percentile(times, 50)), float(np.percentile(times, 99))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", help="policy file (.pt); default: the default architecture, random weights")
    parser.add_argument("--steps", type=int, default=2000)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    torch.set_num_threads(1)
    team = load_policy(args.policy) if args.policy else TeamPolicy(PolicyConfig()).eval()
    net = team.nets[0]
    with tempfile.TemporaryDirectory() as tmp:
        path = export_network(net, build_card(team, WorldConfig(), {}, {}), Path(tmp) / "p.onnx")
        graph = OnnxPolicy(path, threads=1)
        d = observation_dim(2)
        window = net.config.window
        print(f"policy step latency, {platform.machine()}, one core, torch {torch.__version__}, "
              f"onnxruntime {__import__('onnxruntime').__version__}, L = {window}, {date.today()}")
        print("| path | batch | p50 µs | p99 µs |\n|---|---|---|---|")
        rows = {}
        for batch in (1, 6):
            obs = np.random.default_rng(0).normal(size=(batch, d)).astype(np.float32)
            state = graph.initial_state(batch)

            def ort_step():
                nonlocal state
                _, _, state = graph.step(obs, state)

            rows[("onnxruntime step", batch)] = percentiles(ort_step, args.steps)
            obs_t = torch.as_tensor(obs)
            tstate = net.init_state(batch)

            def torch_step():
                nonlocal tstate
                with torch.no_grad():
                    _, _, *tstate = net.step(obs_t, *tstate)

            rows[("torch eager step", batch)] = percentiles(torch_step, args.steps // 2)
            history = torch.as_tensor(np.random.default_rng(1).normal(size=(batch, window + 1, d)), dtype=torch.float32)

            def recompute():
                with torch.no_grad():
                    net(history)

            rows[("torch full-window recompute", batch)] = percentiles(recompute, args.steps // 4)
        for (name, batch), (p50, p99) in rows.items():
            print(f"| {name} | {batch} | {p50:.1f} | {p99:.1f} |")
        for batch in (1, 6):
            ratio = rows[("torch full-window recompute", batch)][0] / rows[("onnxruntime step", batch)][0]
            print(f"batch {batch}: full-window recompute / onnxruntime step = {ratio:.1f}× (p50)")


if __name__ == "__main__":
    main()

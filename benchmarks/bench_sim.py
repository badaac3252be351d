"""Benchmark: pool-world throughput in agent-steps per second on one core.

An agent-step is one pursuer's control step (dt of simulated time, all sub-steps,
the evader's policy, rewards and observations included). Random pursuer actions, so
the pursuers' own policy cost is not counted. Prints a Markdown table.

    python benchmarks/bench_sim.py [--batches 1 64 4096] [--pursuers 2] [--seconds 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from sharkswarm.sim.evaders import make_evader
from sharkswarm.sim.world import PoolWorld, WorldConfig


def agent_steps_per_second(batch: int, n_pursuers: int, evader: str, seconds: float, repeats: int = 5) -> float:
    """Median over `repeats` timed runs of ≈ seconds/repeats each."""
    world = PoolWorld(WorldConfig(n_pursuers=n_pursuers, horizon=10**9), batch_size=batch,
                      evader=make_evader(evader))
    world.reset(seeds=np.arange(batch))
    rng = np.random.default_rng(0)
    actions = rng.uniform(-2, 2, size=(64, batch, n_pursuers, 2))
    rates = []
    for _ in range(repeats):
        steps, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds / repeats:
            world.step(actions[steps % 64])
            steps += 1
            if world.done.any():  # keep every environment busy
                world.reset(seeds=np.arange(batch) + steps)
        rates.append(steps * batch * n_pursuers / (time.perf_counter() - start))
    return float(np.median(rates))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 64, 4096])
    parser.add_argument("--pursuers", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    print(f"pool world throughput, {args.pursuers} pursuers, one core, {platform.processor() or platform.machine()}, "
          f"numpy {np.__version__}")
    print("| B | evader | agent-steps/s |\n|---|---|---|")
    for evader in ("random", "heuristic"):
        for b in args.batches:
            rate = agent_steps_per_second(b, args.pursuers, evader, args.seconds)
            print(f"| {b} | {evader} | {rate:,.0f} |")


if __name__ == "__main__":
    main()

"""Benchmark: env steps per CPU second of the BenchMARL baselines (MAPPO, MHPPO, MASAC) on the batched pool
env (experiments/pool_env.py) and, in the same run, on the one-environment-at-a-time path they trained on
before it: TorchRL's PettingZoo wrapper over sim/env.py's env, num_envs of them in BenchMARL's SerialEnv
(`OneAtATimeTask` below, that adapter as it was). Prints a Markdown table.

    python benchmarks/bench_baselines.py [--methods mappo mhppo masac] [--teams 2 6] [--batches 2] [--repeats 3]
    python benchmarks/bench_baselines.py --curve --methods mappo --teams 2 --batches 40 --out runs/curve

A measurement is `baselines.train` on a suite cell's world and evaders (models/magrpo.py preset `scratch`,
seed 1) with the suite's full-size settings (10 environments, 4 800-frame batches, 20 epochs; MASAC 800
gradient steps per batch) for `--batches` batches in a fresh folder and a process of its own, as a suite
cell runs (a second BenchMARL experiment in one process costs several times the CPU of the first); the figure
is the trainer's own count (CostMeter: process CPU from set-up on, split into collection and learning).
Median of `--repeats`, the two envs taking turns so that the machine's load falls on both alike; torch on
one thread, as in the cells, for both envs (closing a SerialEnv sets torch's thread count back up to the
count TorchRL saw at its import, which would put the former adapter's learning on every core).
`--curve`: one longer run of each method on each env, their learning curves (log.csv per batch) side by side.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import torch
import torchrl
from torchrl.envs import PettingZooWrapper

from sharkswarm.experiments import baselines, cells
from sharkswarm.models import magrpo
from sharkswarm.sim.env import PoolPursuitEnv
from sharkswarm.sim.evaders import make_evader
from sharkswarm.sim.world import WorldConfig

FRAMES = 4800  # one batch of the suite's baselines
_instances = itertools.count()  # the former adapter's place in the evader list: a process-wide count of env instances


class RotatingPoolPursuitEnv(PoolPursuitEnv):
    """sim/env.py's env whose episodes take the training evaders in turn, from its own place in the list."""

    def __init__(self, config: WorldConfig, evaders: list[str], offset: int):
        super().__init__(config.n_pursuers, evaders[0], config)
        self._evaders, self._episode = [make_evader(name) for name in evaders], offset

    def reset(self, seed: int | None = None, options: dict | None = None):
        self.world.evader = self._evaders[self._episode % len(self._evaders)]
        self._episode += 1
        return super().reset(seed, options)


class OneAtATimeTask(baselines.PoolTask):
    """The baselines' former env: one PettingZoo env per environment, which BenchMARL steps in a SerialEnv."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None, device):
        world, evaders = WorldConfig.from_dict(self.config["world"]), list(self.config["evaders"])
        return lambda: PettingZooWrapper(RotatingPoolPursuitEnv(world, evaders, next(_instances)),
                                         categorical_actions=True, seed=seed, device=device, use_mask=False)


ENVS = {"batched": baselines.PoolTask, "one-at-a-time": OneAtATimeTask}


def run(method: str, n_pursuers: int, env: str, batches: int, out: Path) -> dict:
    """One training of `batches` batches into `out`, in a process of its own; the trainer's figures."""
    done = subprocess.run([sys.executable, __file__, "--one", method, str(n_pursuers), env, str(batches), str(out)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{method} with {n_pursuers} pursuers on the {env} env failed: {done.stderr[-2000:]}")
    return json.loads(done.stdout.splitlines()[-1])


def train_one(method: str, n_pursuers: int, env: str, batches: int, out: Path) -> dict:
    """The training `run` measures, in this process."""
    torch.set_num_threads(1)
    torchrl._THREAD_POOL_INIT = 1  # what a closing SerialEnv restores (module docstring)
    cfg = cells.recipe(cells.Cell(method, n_pursuers, 1), quick=False)
    world, evaders = magrpo.world_config(cfg), magrpo.training_evaders(cfg)
    task = ENVS[env]("POOL", {"world": world.to_dict(), "evaders": list(evaders)})
    return baselines.train(method, world, evaders, batches * FRAMES, 1, out, task=task)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--methods", nargs="+", default=list(baselines.METHODS), choices=baselines.METHODS)
    parser.add_argument("--teams", nargs="+", type=int, default=[2, 6])
    parser.add_argument("--batches", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--curve", action="store_true", help="one run per method and env: the learning curves")
    parser.add_argument("--out", default=None, help="where the runs go (default: a temporary folder)")
    parser.add_argument("--one", nargs=5, metavar=("METHOD", "PURSUERS", "ENV", "BATCHES", "OUT"),
                        help="one training (a measurement's own process): prints its figures as JSON")
    args = parser.parse_args()
    if args.one:
        method, n, env, batches, out = args.one
        print(json.dumps(train_one(method, int(n), env, int(batches), Path(out))))
        return
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(args.out or scratch)
        if args.curve:
            curves(args, root)
        else:
            throughput(args, root)


def throughput(args, root: Path) -> None:
    print("| method | pursuers | env | env steps | training CPU s | collection CPU s | env steps / CPU s (median) |")
    print("|---|---|---|---|---|---|---|")
    for method, n in itertools.product(args.methods, args.teams):
        figures = {env: [] for env in ENVS}
        for k, env in itertools.product(range(args.repeats), ENVS):
            figures[env].append(run(method, n, env, args.batches, root / f"{method}-n{n}-{env}-{k}"))
        for env, runs in figures.items():
            rate = statistics.median(r["env_steps"] / r["cpu_s"] for r in runs)
            print(f"| {method} | {n} | {env} | {runs[0]['env_steps']} | {statistics.median(r['cpu_s'] for r in runs):.1f} "
                  f"| {statistics.median(r['collection_cpu_s'] for r in runs):.1f} | {rate:.0f} |", flush=True)


def curves(args, root: Path) -> None:
    print("| method | pursuers | env steps | " + " | ".join(f"{env}: return, captures / episodes" for env in ENVS) + " |")
    print("|---|---|---|" + "---|" * len(ENVS))
    for method, n in itertools.product(args.methods, args.teams):
        logs = {}
        for env in ENVS:
            run(method, n, env, args.batches, root / f"{method}-n{n}-{env}")
            logs[env] = list(csv.DictReader((root / f"{method}-n{n}-{env}" / "log.csv").open()))
        for rows in zip(*logs.values()):
            print(f"| {method} | {n} | {rows[0]['env_steps']} | " + " | ".join(
                f"{float(r['episode_return']):.2f}, {r['captures']} / {r['episodes']}" for r in rows) + " |", flush=True)


if __name__ == "__main__":
    main()

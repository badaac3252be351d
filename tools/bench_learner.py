"""Benchmark: one PPO minibatch of the `scratch` preset, forward + backward (docs/benchmarks.md, "Learner").

The PPO epochs are ≈ 70 % of an update's CPU time at K = 4 (the 700-update recipe) and ≈ 55 % at
the `scratch` preset's K = 2 (2026-12-18: 3.9 against 2.5 CPU s an update), and the relational BiMamba2 over
every step's N + 1 tokens ≈ 80 % of the policy's forward + backward. This times that pass
(one torch thread; a minibatch is a quarter of the update's 80 episodes: 20 × 2 pursuers ×
60 steps) for the working tree's models/mamba2.py and, interleaved in the same process, for
the Mamba2 layer of each `--baseline` git revision, and checks that each gives the same μ.
Prints the median seconds per pass of `--rounds` rounds and the ratio to the first baseline.

    python tools/bench_learner.py --baseline HEAD~1 [--baseline REV …] [--rounds 7]
"""

from __future__ import annotations

import argparse
import importlib.util
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

import torch

from sharkswarm.models import mamba2
from sharkswarm.models.magrpo import make_config
from sharkswarm.models.policy import TeamPolicy
from sharkswarm.sim.observation import observation_dim

MAMBA2_PATH = "models/mamba2.py"


def mamba2_forward_at(revision: str, tmp: Path):
    """Mamba2.forward as models/mamba2.py has it at a git revision."""
    source = subprocess.run(["git", "show", f"{revision}:{MAMBA2_PATH}"], capture_output=True, text=True,
                            cwd=Path(__file__).resolve().parents[1])
    if source.returncode:
        sys.exit(f"git show {revision}:{MAMBA2_PATH} failed: {source.stderr.strip()}")
    path = tmp / f"mamba2_{len(list(tmp.iterdir()))}.py"
    path.write_text(source.stdout)
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.Mamba2.forward


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", action="append", default=[], help="git revision to compare with")
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--passes", type=int, default=3, help="passes per round")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    team = TeamPolicy(make_config("scratch").policy, shared=True, n_pursuers=2)
    obs = torch.randn(20, 2, 60, observation_dim(2))

    def forward_backward():
        mu, sigma = team(obs)
        (mu.sum() + sigma.sum()).backward()

    with tempfile.TemporaryDirectory() as tmp:
        variants = {"working tree": mamba2.Mamba2.forward}
        variants.update({rev: mamba2_forward_at(rev, Path(tmp)) for rev in args.baseline})
        times, mus = {name: [] for name in variants}, {}
        try:
            for _ in range(args.rounds):
                for name, forward in variants.items():
                    mamba2.Mamba2.forward = forward
                    with torch.no_grad():
                        mus[name] = team(obs)[0]
                    forward_backward()  # warm
                    start = time.perf_counter()
                    for _ in range(args.passes):
                        forward_backward()
                    times[name].append((time.perf_counter() - start) / args.passes)
        finally:
            mamba2.Mamba2.forward = variants["working tree"]
    print(f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {platform.processor() or platform.machine()}, "
          f"torch {torch.__version__}, 1 thread; median of {args.rounds} rounds × {args.passes} passes\n")
    print("| Mamba2 of | s per minibatch pass | ratio | max |Δμ| |\n|---|---|---|---|")
    reference = statistics.median(times[args.baseline[0]]) if args.baseline else None
    for name, values in times.items():
        median = statistics.median(values)
        ratio = f"{median / reference:.2f}" if reference else "—"
        delta = (mus[name] - mus["working tree"]).abs().max().item()
        print(f"| {name} | {median:.3f} | {ratio} | {delta:.1e} |")


if __name__ == "__main__":
    main()

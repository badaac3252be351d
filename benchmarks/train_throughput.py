"""Benchmark `train-throughput`: MAGRPO training speed of this working tree against a git revision.

Runs `shark-policy train --preset PRESET --fresh --threads 1 updates=N seed=S [KEY=VALUE …]` for the working tree
and for `--baseline REV` (checked out into a temporary git worktree), each in its own process,
alternating between the two for `--repeats` rounds, and prints for both the agent-steps (training
episodes' steps × pursuers) per CPU-second and per wall-second, with the ratio of the medians:

    steady    updates 2 … N − 1, from the run's log.csv (its cpu_s and wall_s columns): the per-update
              cost, without start-up, the first update's warm-up and the final evaluation
    whole run the process's CPU time (getrusage of the child) and wall time, start-up to exit

Each version is imported from its own tree through a folder of symbolic links that lays the
top-level folders out as the `sharkswarm` package (pyproject's package-dir), so nothing is
installed. docs/benchmarks.md gives the method and the latest figures.

    python benchmarks/train_throughput.py --baseline 9e4e251 [--preset scratch] [--updates 12] [--repeats 3]
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# the child: the CLI's own entry point, so the run is what a user's `shark-policy train` does
CHILD = "import sys; from sharkswarm.models.cli import main; sys.exit(main(sys.argv[1:]))"


def package_shim(tree: Path, into: Path) -> Path:
    """A folder whose `sharkswarm/` is `tree`'s package laid out as pyproject's package-dir maps it."""
    mapping = tomllib.loads((tree / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    package = into / "sharkswarm"
    package.mkdir(parents=True)
    for entry in (tree / mapping["sharkswarm"]).iterdir():
        (package / entry.name).symlink_to(entry)
    for name, folder in mapping.items():
        if name != "sharkswarm":
            (package / name.removeprefix("sharkswarm.")).symlink_to(tree / folder)
    return into


@contextlib.contextmanager
def revision_tree(revision: str, into: Path):
    """`revision` checked out into the git worktree `into`, removed again on every path."""
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "--quiet", str(into), revision], check=True)
    try:
        yield into
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(into)], check=False)


def run_once(shim: Path, out: Path, args) -> dict:
    """One training run in a fresh process → its throughput figures."""
    cmd = [sys.executable, "-c", CHILD, "train", "--preset", args.preset, "--out", str(out), "--fresh", "--quiet",
           "--threads", "1", f"updates={args.updates}", f"seed={args.seed}", *args.overrides]
    out.mkdir(parents=True)
    with (out / "stderr.txt").open("w") as stderr:
        t0 = time.perf_counter()
        child = subprocess.Popen(cmd, env=dict(os.environ, PYTHONPATH=str(shim)), cwd=out,
                                 stdout=subprocess.DEVNULL, stderr=stderr)
        _, status, usage = os.wait4(child.pid, 0)  # reaps it, with its CPU time
        wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status):
        sys.exit(f"training failed ({' '.join(cmd[3:])}):\n{(out / 'stderr.txt').read_text()[-2000:]}")
    rows = list(csv.DictReader((out / "log.csv").open()))
    config = json.loads((out / "config.json").read_text())["config"]
    steps = config["groups"] * config["group_size"] * config["horizon"] * config["n_pursuers"]  # agent-steps / update
    first, last = rows[0], rows[-2]  # updates 1 and N − 1: the deltas cover updates 2 … N − 1
    updates = int(last["update"]) - int(first["update"])
    cpu = float(last["cpu_s"]) - float(first["cpu_s"])
    run_cpu = usage.ru_utime + usage.ru_stime
    return dict(steady_cpu=steps * updates / cpu,
                steady_wall=steps * updates / (float(last["wall_s"]) - float(first["wall_s"])),
                whole_cpu=steps * len(rows) / run_cpu, whole_wall=steps * len(rows) / wall,
                cpu_per_update=cpu / updates, run_cpu_s=run_cpu, run_wall_s=wall)


def machine() -> str:
    model = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                  if line.startswith("model name")), platform.processor()) if Path("/proc/cpuinfo").exists() else ""
    return f"{model}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, help="git revision to compare with")
    parser.add_argument("--preset", default="scratch")
    parser.add_argument("--updates", type=int, default=12, help="updates per run (≥ 4; periodic evaluations "
                        "fall outside the steady window when it is below the preset's eval_every)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", help="write the figures here")
    parser.add_argument("overrides", nargs="*", default=["eval_episodes=50"], metavar="KEY=VALUE",
                        help="config overrides for both versions (default: eval_episodes=50, the final "
                             "evaluation's size, outside the steady window)")
    args = parser.parse_args()
    if args.updates < 4:
        parser.error("--updates must be at least 4")
    # the runs start in their own folders: a value naming a file from here (init_policy=…) goes as its absolute path
    args.overrides = [f"{key}={Path(value).resolve()}" if value and Path(value).is_file() else f"{key}={value}"
                      for key, _, value in (o.partition("=") for o in args.overrides)]
    with tempfile.TemporaryDirectory(prefix="train-throughput-") as tmp:
        tmp = Path(tmp)
        with revision_tree(args.baseline, tmp / "baseline") as base_tree:
            versions = {"baseline": package_shim(base_tree, tmp / "shim-baseline"),
                        "working tree": package_shim(ROOT, tmp / "shim-current")}
            figures = {name: [] for name in versions}
            for r in range(args.repeats):
                for name, shim in versions.items():
                    out = tmp / "runs" / f"{name.replace(' ', '-')}-{r}"
                    figures[name].append(run_once(shim, out, args))
                    print(f"round {r + 1}/{args.repeats} {name}: "
                          f"{figures[name][-1]['steady_cpu']:.0f} agent-steps per CPU-second (steady)", flush=True)
    medians = {name: {k: statistics.median(f[k] for f in runs) for k in runs[0]} for name, runs in figures.items()}
    base, cur = medians["baseline"], medians["working tree"]
    head = subprocess.run(["git", "-C", str(ROOT), "describe", "--always", "--dirty"], capture_output=True,
                          text=True).stdout.strip()
    print(f"\nmachine: {machine()}\npreset {args.preset}, {args.updates} updates, seed {args.seed}, "
          f"median of {args.repeats} alternating rounds; baseline {args.baseline}, working tree {head}")
    print(f"{'agent-steps per':<24}{'baseline':>12}{'working tree':>14}{'ratio':>8}")
    for key, label in (("steady_cpu", "CPU-second (steady)"), ("steady_wall", "wall-second (steady)"),
                       ("whole_cpu", "CPU-second (whole run)"), ("whole_wall", "wall-second (whole run)")):
        print(f"{label:<24}{base[key]:>12.0f}{cur[key]:>14.0f}{cur[key] / base[key]:>8.2f}")
    print(f"{'CPU s per update':<24}{base['cpu_per_update']:>12.3f}{cur['cpu_per_update']:>14.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps(dict(machine=machine(), args=vars(args), head=head, runs=figures,
                                                   medians=medians), indent=2) + "\n")


if __name__ == "__main__":
    main()

"""The suite: which cells each figure needs, running them (local processes or a Ray cluster), gathering
their records into one JSON and one CSV per experiment.

Cells are shared: Fig. 4, Fig. 5 and Table I's full row read the same 2-pursuer M²GRPO cells, Fig. 6's
2-pursuer points are Fig. 4's. Every cell runs in a fresh process (`python -m sharkswarm.experiments.cells`),
so that its CPU time and peak memory are its own; finished cells (out/cells/<id>/result.json) are skipped,
interrupted ones resume from their trainer's checkpoint.
"""

from __future__ import annotations

import csv
import json
import logging
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict
from pathlib import Path

from ..models.evaluate import wilson_interval
from .cells import Cell

log = logging.getLogger(__name__)
SEEDS = (1, 2, 3)  # training seeds of every 2-pursuer cell
SCALING_SEEDS = (1,)  # training seeds of Fig. 6's 3–6-pursuer cells
TEAM_SIZES = (2, 3, 4, 5, 6)
FIG4_METHODS = ("m2grpo", "happo", "mappo", "masac")
FIG6_METHODS = ("m2grpo", "mappo", "mhppo", "masac")
ABLATIONS = ("full", "no_history", "no_relation", "no_relation_strict", "mlp")
EXPERIMENTS = ("fig4", "fig5", "fig6", "table1")


def _variant(method: str) -> str:
    return "full" if method == "m2grpo" else ""


def experiment_cells(name: str, seeds: tuple[int, ...] = SEEDS, scaling_seeds: tuple[int, ...] = SCALING_SEEDS,
                     team_sizes: tuple[int, ...] = TEAM_SIZES) -> list[Cell]:
    """The cells an experiment reads ("all": the union), in a fixed order."""
    if name == "all":
        return list(dict.fromkeys(c for e in EXPERIMENTS for c in experiment_cells(e, seeds, scaling_seeds, team_sizes)))
    if name in ("fig4", "fig5"):
        return [Cell(m, 2, s, _variant(m)) for m in FIG4_METHODS for s in seeds]
    if name == "fig6":
        return [Cell(m, n, s, _variant(m)) for m in FIG6_METHODS for n in team_sizes
                for s in (seeds if n == 2 else scaling_seeds)]
    if name == "table1":
        return [Cell("m2grpo", 2, s, v) for v in ABLATIONS for s in seeds]
    raise ValueError(f"unknown experiment {name!r}; choose from {[*EXPERIMENTS, 'all']}")


def _cell_command(cell: Cell, cells_dir: Path, quick: bool, episodes: int | None, updates: int | None) -> list[str]:
    return [sys.executable, "-m", "sharkswarm.experiments.cells", json.dumps(asdict(cell)), str(cells_dir),
            *(["--quick"] if quick else []), *(["--episodes", str(episodes)] if episodes else []),
            *(["--updates", str(updates)] if updates else [])]


def run_cell_process(cell: Cell, cells_dir: str | Path, quick: bool, episodes: int | None,
                     updates: int | None = None) -> dict:
    """Run one cell in its own process (skipped when finished) and return its record; RuntimeError with the
    process's last output if it fails."""
    cells_dir = Path(cells_dir)
    result = cells_dir / cell.id / "result.json"
    if not result.exists():
        run = subprocess.run(_cell_command(cell, cells_dir, quick, episodes, updates), capture_output=True, text=True)
        if run.returncode != 0:
            raise RuntimeError(f"cell {cell.id} failed (exit {run.returncode}): {run.stderr[-2000:]}")
    return json.loads(result.read_text())


def run_cells(cells: list[Cell], out: str | Path, quick: bool = False, jobs: int = 1, ray_address: str | None = None,
              episodes: int | None = None, updates: int | None = None) -> list[dict]:
    """Every cell's record, running the unfinished ones on `jobs` local processes or, with `ray_address`,
    one Ray task per cell on that cluster (each task runs the cell's process on its node and returns the
    record, which is written here too, so that the records gather in `out` whatever the nodes share)."""
    cells_dir = Path(out) / "cells"
    cells_dir.mkdir(parents=True, exist_ok=True)
    todo = [c for c in cells if not (cells_dir / c.id / "result.json").exists()]
    log.info("%d cells, %d to run", len(cells), len(todo))
    if todo and ray_address:
        for record in _run_on_ray(todo, cells_dir, quick, episodes, updates, ray_address):
            path = cells_dir / record["id"] / "result.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(record, indent=2) + "\n")
    elif todo:
        if jobs < 1:
            raise ValueError(f"--jobs must be >= 1, got {jobs}")
        with ThreadPoolExecutor(max_workers=jobs) as pool:  # threads that each wait on one cell's process
            list(pool.map(lambda c: run_cell_process(c, cells_dir, quick, episodes, updates), todo))
    return [json.loads((cells_dir / c.id / "result.json").read_text()) for c in cells]


def _run_on_ray(cells: list[Cell], cells_dir: Path, quick: bool, episodes: int | None, updates: int | None,
                address: str) -> list[dict]:
    """One Ray task (1 CPU) per cell on the cluster at `address`; the connection is closed on every path."""
    import ray

    ray.init(address=address, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(run_cell_process)
        return ray.get([task.remote(c, str(cells_dir), quick, episodes, updates) for c in cells])
    finally:
        ray.shutdown()


# ---- gathering -------------------------------------------------------------------------------------------
CSV_FIELDS = ["id", "method", "variant", "n_pursuers", "seed", "evader", "episodes", "successes", "success_rate",
              "ci_low", "ci_high", "mean_steps_to_capture", "steps_std", "env_steps", "budget_env_steps",
              "train_wall_s", "train_cpu_s", "peak_rss_mib"]


def summarise(records: list[dict]) -> list[dict]:
    """One row per (method, variant, team size, evader): trials pooled over the seeds, the success rate with
    its Wilson 95 % interval, the seeds' own rates, the mean steps to capture over every capture with a
    95 % interval (normal approximation), and the mean training cost per seed."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        for evader, e in r["evaluation"].items():
            key = (r["cell"]["method"], r["cell"]["variant"], r["cell"]["n_pursuers"], evader)
            groups.setdefault(key, []).append(dict(e, **{k: r[k] for k in ("train_cpu_s", "train_wall_s",
                                                                             "peak_rss_mib", "env_steps")}))
    rows = []
    for (method, variant, n, evader), es in sorted(groups.items()):
        successes, episodes = sum(e["successes"] for e in es), sum(e["episodes"] for e in es)
        low, high = wilson_interval(successes, episodes)
        caught = [(e["successes"], e["mean_steps_to_capture"], e["steps_std"]) for e in es if e["successes"]]
        count = sum(c for c, _, _ in caught)
        mean = sum(c * m for c, m, _ in caught) / count if count else None
        half = None
        if count > 1:  # the pooled variance of every capture's steps
            ss = sum((c - 1) * (s or 0.0) ** 2 + c * (m - mean) ** 2 for c, m, s in caught)
            half = 1.96 * (ss / (count - 1) / count) ** 0.5
        rows.append(dict(method=method, variant=variant, n_pursuers=n, evader=evader, seeds=len(es),
                         episodes=episodes, successes=successes, success_rate=successes / episodes, ci_low=low,
                         ci_high=high, seed_rates=[e["success_rate"] for e in es], mean_steps=mean,
                         steps_ci=half, train_cpu_s=sum(e["train_cpu_s"] for e in es) / len(es),
                         train_wall_s=sum(e["train_wall_s"] for e in es) / len(es),
                         peak_rss_mib=max(e["peak_rss_mib"] for e in es),
                         env_steps=sum(e["env_steps"] for e in es) / len(es)))
    return rows


def write_results(name: str, records: list[dict], out: str | Path, command: str) -> dict:
    """out/<name>.json (every cell's record and the summary) and out/<name>.csv (one row per cell and evader)."""
    out = Path(out)
    summary = summarise(records)
    doc = dict(experiment=name, command=command, quick=any(r["quick"] for r in records),
               code_versions=sorted({r["code_version"] for r in records}), summary=summary, cells=records)
    (out / f"{name}.json").write_text(json.dumps(doc, indent=2) + "\n")
    with (out / f"{name}.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, CSV_FIELDS)
        writer.writeheader()
        for r in records:
            for evader, e in r["evaluation"].items():
                writer.writerow(dict(id=r["id"], **r["cell"], evader=evader, **{k: e[k] for k in (
                    "episodes", "successes", "success_rate", "ci_low", "ci_high", "mean_steps_to_capture",
                    "steps_std")}, **{k: r[k] for k in ("env_steps", "budget_env_steps", "train_wall_s",
                                                        "train_cpu_s", "peak_rss_mib")}))
    return doc


def cost(records: list[dict], machines: tuple[int, ...] = (1, 4, 16), cores: int = 2) -> dict:
    """Per method the mean training CPU, wall time, peak memory and env steps per CPU second over its cells;
    and the suite's makespan on K machines of `cores` cores each, one cell per core (longest cells first:
    the larger of total CPU / cores and the longest cell, a lower bound that greedy scheduling nears)."""
    per_method: dict[str, list[dict]] = {}
    for r in records:
        per_method.setdefault(r["cell"]["method"], []).append(r)
    methods = {m: dict(cells=len(rs), train_cpu_s=sum(r["train_cpu_s"] for r in rs) / len(rs),
                       train_wall_s=sum(r["train_wall_s"] for r in rs) / len(rs),
                       peak_rss_mib=max(r["peak_rss_mib"] for r in rs),
                       env_steps_per_cpu_s=sum(r["env_steps"] for r in rs) / sum(r["train_cpu_s"] for r in rs))
               for m, rs in sorted(per_method.items())}
    cell_cpu = sorted((r["attempt_cpu_s"] for r in records), reverse=True)
    total = sum(cell_cpu)
    makespan = {k: max(total / (k * cores), cell_cpu[0] if cell_cpu else 0.0) for k in machines}
    return dict(methods=methods, total_cpu_s=total, cores_per_machine=cores, makespan_s=makespan)

"""`shark-policy experiment NAME`: the paper's Figs. 4–6 and Table I, reproduced side by side (docs/experiments.md).

Registered into shark-policy through the `sharkswarm.shark_policy` entry point (pyproject.toml); this module
imports no torch, BenchMARL or Ray: the cells' own processes do.
"""

from __future__ import annotations

import logging
import shlex
from pathlib import Path

import click

from ..cli import CONTEXT

NAMES = ("fig4", "fig5", "fig6", "table1", "all")


def _seeds(ctx, param, value):
    """Comma-separated training seeds (integers >= 0), or None for the default."""
    if value is None:
        return None
    try:
        seeds = tuple(int(s) for s in value.split(","))
    except ValueError:
        raise click.BadParameter(f"comma-separated integers, got {value!r}") from None
    if min(seeds) < 0:
        raise click.BadParameter(f"seeds must be >= 0, got {value!r}")
    return seeds


def _command(name, out, seeds, scaling_seeds, jobs, ray, episodes, updates, quick) -> str:
    """The command line that makes these results (written next to them)."""
    words = ["shark-policy", "experiment", name, "--out", out]
    for flag, value in (("--seeds", seeds), ("--scaling-seeds", scaling_seeds)):
        if value:
            words += [flag, ",".join(map(str, value))]
    for flag, value in (("--jobs", jobs), ("--ray", ray), ("--episodes", episodes), ("--updates", updates)):
        if value is not None:
            words += [flag, str(value)]
    return shlex.join(words + (["--quick"] if quick else []))


@click.command("experiment", context_settings=CONTEXT)
@click.argument("name", type=click.Choice(NAMES))
@click.option("--out", default="runs/experiments", show_default=True,
              help="results folder: cells/<id>/, NAME.json/.csv/.png/.md")
@click.option("--quick", is_flag=True, help="every cell tiny (seconds): checks the machinery, not the paper")
@click.option("--jobs", type=click.IntRange(min=1), default=1, show_default=True,
              help="cells run at once on local processes")
@click.option("--ray", metavar="ADDRESS", help="run the cells on this Ray cluster (one task per cell)")
@click.option("--seeds", callback=_seeds, help="training seeds of the 2-pursuer cells (default 1,2,3)")
@click.option("--scaling-seeds", callback=_seeds, help="seeds of Fig. 6's 3–6-pursuer cells (default 1)")
@click.option("--episodes", type=click.IntRange(min=1), help="test trials per cell and evader (default 500; --quick 16)")
@click.option("--updates", type=click.IntRange(min=1), help="a shorter schedule: M²GRPO's updates, every method's "
              "budget scaled with it (for measuring throughput, not the paper's figures)")
def cmd_experiment(name, out, quick, jobs, ray, seeds, scaling_seeds, episodes, updates) -> None:
    """Reproduce the paper's Figs. 4–6 and Table I: M²GRPO against MAPPO, HAPPO, MASAC and MHPPO, and its
    ablations (needs the experiments extra). NAME: fig4, fig5, fig6, table1 or all (the cells are shared)."""
    from . import report, suite

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    seeds, scaling_seeds = seeds or suite.SEEDS, scaling_seeds or suite.SCALING_SEEDS
    cells = suite.experiment_cells(name, seeds, scaling_seeds)
    records = suite.run_cells(cells, out, quick=quick, jobs=jobs, ray_address=ray, episodes=episodes, updates=updates)
    command = _command(name, out, seeds, scaling_seeds, jobs, ray, episodes, updates, quick)
    folder = Path(out)
    for each in (suite.EXPERIMENTS if name == "all" else (name,)):
        ids = {c.id for c in suite.experiment_cells(each, seeds, scaling_seeds)}
        mine = [r for r in records if r["id"] in ids]
        doc = suite.write_results(each, mine, folder, command)
        report.plot(each, doc["summary"], folder / f"{each}.png")
        (folder / f"{each}.md").write_text(report.markdown(each, doc["summary"], command, suite.cost(mine)))
        click.echo(f"{each}: {len(mine)} cells → {folder}/{each}.json, .csv, .png, .md")


@click.command("happo-spread", context_settings=CONTEXT)
@click.option("--out", required=True, help="folder for log.csv, curve.png and the checkpoint")
@click.option("--env-steps", type=click.IntRange(min=1), default=1_000_000, show_default=True,
              help="the training budget in environment steps (HARL's MPE runs: 10 million)")
@click.option("--seed", type=click.IntRange(min=0), default=1, show_default=True, help="training seed")
def cmd_happo_spread(out, env_steps, seed) -> None:
    """HAPPO (experiments/happo.py) on MPE simple_spread: the check against its published curve (docs/experiments.md)."""
    from . import happo
    happo.spread_demo(Path(out), env_steps, seed)


def register(group: click.Group) -> None:
    """Add the `experiment` and `happo-spread` commands to shark-policy's group."""
    group.add_command(cmd_experiment)
    group.add_command(cmd_happo_spread)

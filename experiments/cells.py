"""One cell of the suite — (method, variant, team size, seed) — trained and evaluated in its own process.

    python -m sharkswarm.experiments.cells CELL_JSON OUT_DIR

trains into OUT_DIR/<cell id>/train (resuming from the trainer's checkpoint there), evaluates the final
policy with the project's evaluator (models/evaluate.py: the same test seeds, 60-step horizon and evaders
for every method, Wilson 95 % intervals) and writes OUT_DIR/<cell id>/result.json with the training wall
time, CPU time (the trainer's own, carried across resumes; and this attempt's, children included), peak
resident memory, the environment steps trained, the config and the code version. A cell whose result.json
exists is finished. Every method gets the env-step budget of the M²GRPO recipe's run (`budget`).
"""

from __future__ import annotations

import csv
import json
import logging
import resource
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

from .. import fields
from ..fields import NonNegativeInt
from ..sim.world import TeamSize, WorldConfig

log = logging.getLogger(__name__)
METHODS = ("m2grpo", "happo", "mappo", "mhppo", "masac")
# Table I's variants of M²GRPO (models/policy.py's switches), two readings of "no relation"
VARIANTS = {"full": [], "no_history": ["policy.use_history=false"], "no_relation": ["policy.use_relation=false"],
            "no_relation_strict": ["policy.use_relation=false", "policy.temporal_teammates=false"],
            "mlp": ["policy.backbone=mlp"]}
EVADERS = ("learned", "random", "heuristic")  # evaluated in every cell
TEST_SEED = 2026  # the evaluation's trial seeds (docs/results.md's test seed), disjoint from training's
RECIPE = "scratch"  # the shipped M²GRPO recipe (models/magrpo.py)
# --quick: every cell tiny (seconds): two updates of one 2-environment group, a 2-epoch baseline batch
QUICK = ["updates=2", "groups=1", "group_size=2", "start_screen=0", "minibatches=1", "epochs=2", "eval_episodes=4", "plot=false"]


@dataclass(frozen=True)
class Cell:
    method: Literal[METHODS]
    n_pursuers: TeamSize
    seed: NonNegativeInt
    variant: str = ""  # M²GRPO's Table I variant ("full" for the recipe); "" for the baselines

    def __post_init__(self) -> None:
        fields.check(self, "cell")
        if (self.method == "m2grpo") != bool(self.variant) or (self.variant and self.variant not in VARIANTS):
            raise ValueError(f"cell variant: m2grpo takes one of {list(VARIANTS)}, the baselines none; "
                             f"got {self.method!r} with {self.variant!r}")

    @property
    def id(self) -> str:
        return f"{self.method}{'-' + self.variant if self.variant else ''}-n{self.n_pursuers}-s{self.seed}"


def recipe(cell: Cell, quick: bool, updates: int | None = None):
    """The M²GRPO training config of this cell's team size and seed (the variant's switches for M²GRPO);
    its world and training evaders are every method's. Its own evaluations off (none periodic, 10 trials at
    the end, which pick a best.pt nobody reads): the final policy is tested, as every method's.
    `updates`: a shorter schedule (every method's budget shrinks with it), for measuring throughput."""
    from ..models import magrpo

    overrides = [f"n_pursuers={cell.n_pursuers}", f"seed={cell.seed}", "eval_every=0", "eval_episodes=10",
                 *VARIANTS.get(cell.variant or "full"), *(QUICK if quick else []),
                 *([f"updates={updates}"] if updates else [])]
    return magrpo.make_config(RECIPE, overrides=overrides)


def budget(cfg) -> int:
    """The env-step budget of every method: every environment step the M²GRPO run takes to train — its
    groups' episodes and the hard-start screening rollouts (whose post-capture slots count too)."""
    return cfg.updates * cfg.groups * cfg.horizon * (cfg.group_size + cfg.start_screen)


def _usage() -> tuple[float, float]:
    """(CPU seconds of this process and its waited-for children, peak RSS of either in MiB)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime
    return cpu, max(own.ru_maxrss, kids.ru_maxrss) / 1024


def train_cell(cell: Cell, folder: Path, quick: bool, updates: int | None) -> tuple[object, dict]:
    """Train the cell's method into `folder`; returns the trained pursuer and the training figures."""
    from ..models import magrpo

    cfg = recipe(cell, quick, updates)
    world, evaders, steps = magrpo.world_config(cfg), magrpo.training_evaders(cfg), budget(cfg)
    if cell.method == "m2grpo":
        from ..models.policy import LearnedPursuer, load_policy

        magrpo.train(cfg, folder, resume=True, progress=False)
        rows = list(csv.DictReader((folder / "log.csv").open()))
        figures = dict(env_steps=steps, cpu_s=float(rows[-1]["cpu_s"]), config=cfg.to_dict())
        return LearnedPursuer(load_policy(folder / "policy.pt"), name=cell.id), figures
    if cell.method == "happo":
        from . import happo

        hcfg = happo.HappoConfig(env_steps=steps, seed=cell.seed, **(dict(n_envs=2, epochs=2) if quick else {}))
        env = happo.PoolVecEnv(world, hcfg.n_envs, evaders, block=1 if quick else 10)
        figures = happo.train(hcfg, env, folder, provenance={"world": world.to_dict(), "evaders": evaders})
        return happo.HappoPursuer(folder / "policy.pt"), dict(figures, config=asdict(hcfg))
    from . import baselines

    figures = baselines.train(cell.method, world, evaders, steps, cell.seed, folder, quick)
    algo, changes = baselines.algorithm_setup(cell.method, steps, world.horizon, quick)
    return baselines.BenchmarlPursuer(folder / "policy.pt"), dict(figures, config=dict(
        algorithm=type(algo).__name__, **asdict(algo), **changes, world=world.to_dict(), evaders=evaders))


def run_cell(cell: Cell, out: str | Path, quick: bool = False, episodes: int | None = None,
             updates: int | None = None) -> dict:
    """Train and evaluate one cell into out/<id>/ (skipped when out/<id>/result.json exists); its record."""
    import torch

    from ..models.evaluate import evaluate
    from ..version import code_version

    folder = Path(out) / cell.id
    result_path = folder / "result.json"
    if result_path.exists():
        return json.loads(result_path.read_text())
    folder.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    torch.manual_seed(cell.seed)
    cpu0, wall0 = _usage()[0], time.perf_counter()
    pursuer, figures = train_cell(cell, folder / "train", quick, updates)
    train_wall, train_attempt_cpu = time.perf_counter() - wall0, _usage()[0] - cpu0
    episodes = episodes or (16 if quick else 500)
    world = WorldConfig(n_pursuers=cell.n_pursuers, observation=getattr(pursuer, "observation", "world-v1"))
    evaluation = {}
    for evader in EVADERS:
        result, trials = evaluate(pursuer, evader, world, episodes=episodes, seed=TEST_SEED)
        steps = trials.steps[trials.captured]
        evaluation[evader] = dict(asdict(result), steps_std=float(steps.std(ddof=1)) if len(steps) > 1 else None)
    cpu, peak = _usage()
    record = dict(cell=asdict(cell), id=cell.id, quick=quick, env_steps=int(figures.pop("env_steps")),
                  budget_env_steps=budget(recipe(cell, quick, updates)), updates=updates, train_wall_s=train_wall,
                  train_cpu_s=float(figures.pop("cpu_s")), attempt_train_cpu_s=train_attempt_cpu,
                  attempt_cpu_s=cpu - cpu0, peak_rss_mib=peak, config=figures.pop("config"), trainer=figures,
                  evaluation=evaluation, test_seed=TEST_SEED, code_version=code_version())
    tmp = result_path.with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.replace(result_path)  # a result.json is always complete
    return record


def main(argv: list[str] | None = None) -> int:
    """Entry point of a cell's own process: CELL_JSON OUT_DIR [--quick] [--episodes N] [--updates K]."""
    argv = sys.argv[1:] if argv is None else argv
    logging.basicConfig(level=logging.WARNING)
    cell = Cell(**json.loads(argv[0]))

    def option(name: str) -> int | None:
        return int(argv[argv.index(name) + 1]) if name in argv else None

    run_cell(cell, argv[1], quick="--quick" in argv, episodes=option("--episodes"), updates=option("--updates"))
    return 0


if __name__ == "__main__":
    sys.exit(main())

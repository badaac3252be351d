"""Training the pursuers against a growing population of evaders: iterated best response (PSRO).

One file, top to bottom. Round k, from the pursuer π_k (π_0 = `init_policy`):

  1. best responses: `responses` fresh DDPG evaders trained against the frozen π_k (models/ddpg_evader.py,
     the exploitability test's recipe: `response_steps` lockstep steps, one seed each), exported to ONNX,
     added to the pool;
  2. exploitability: π_k's catch rate against each of them, on fresh seeds; the lowest is the curve the
     loop is judged by (one DDPG run is a noisy test of a pursuer: more than one makes the stop rule
     harder to meet by luck); it stops once that lowest rate is at least `target`;
  3. meta-strategy: π_k's catch rate c_i against every pool member i (the base evaders, flee, random and
     the scripted ones, and every earlier round's best response); member i's share of the next training
     groups is λ / |pool| + (1 − λ) (1 − c_i) / Σ_j (1 − c_j) with λ = `uniform_share`: half
     fictitious play (every member alike, nothing forgotten), half prioritised towards what π_k loses to
     (PFSP), rounded to `slots` whole turns with at least one each;
  4. π_{k+1}: MAGRPO from π_k (models/magrpo.py preset `robust`, `updates` updates) against the pool at
     those shares.

Every round keeps its evaders (round_k/response/, response.onnx; response_j/, response_j.onnx for the
j-th of several), the command that trained each (its config.json), its figures (round_k/exploit.json,
exploit_j.json, round_k/meta.json) and one row of
OUT/rounds.csv; the loop resumes where it stopped (each step is skipped once its output exists, and
the trainings resume from their checkpoints).
"""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated

import numpy as np

from .. import fields
from ..fields import Fraction, PositiveInt, Range
from ..sim.evaders import check_training_evader, make_evader
from ..sim.world import PoolWorld, WorldConfig
from ..version import code_version
from . import ddpg_evader, magrpo
from .evaluate import episode_seeds, make_pursuer, rollout, wilson_interval
from .export import export_evader

ROUND_FIELDS = ["round", "pursuer", "response", "response_catch", "response_ci_low", "response_ci_high",
                "pool_mean_catch", "pool_min_catch", "response_cpu_s", "pursuer_cpu_s"]
EXPLOITABILITY_SEEDS = (77, 78, 79)  # the test's best responses (docs/results.md): never a round's seed


@dataclass
class PopulationConfig:
    rounds: PositiveInt = 6  # at most this many rounds
    target: Annotated[float, Range(ge=0, le=1)] = 0.9  # stop once π_k catches its fresh best response this often
    init_policy: str = str(Path(__file__).parent / "policies" / "m2grpo_scratch.pt")  # π_0: the from-scratch policy
    base_evaders: list[str] = field(default_factory=lambda: ["heuristic", "random", "learned", "juke", "maxmin",
                                                              "gap", "switch"])
    response_steps: PositiveInt = 20_000  # DDPG lockstep steps of each best response (the exploitability test's)
    responses: PositiveInt = 1  # fresh best responses per round
    response_seed: int = 1000  # round k's j-th best response trains with seed response_seed + k · responses + j
    updates: PositiveInt = 300  # MAGRPO updates per round
    uniform_share: Fraction = 0.5  # λ of the meta-strategy (module docstring)
    slots: PositiveInt = 24  # turns the training groups take the pool in (the shares' resolution)
    eval_episodes: PositiveInt = 300  # trials per pool member for the meta-strategy
    test_episodes: PositiveInt = 500  # trials against each round's best response
    seed: int = 1
    train: dict = field(default_factory=dict)  # overrides of the MAGRPO config (over the preset `robust`)

    def __post_init__(self) -> None:
        fields.check(self, "population config")
        for name in self.base_evaders:
            check_training_evader(name, "population config.base_evaders")
        if self.response_seed + self.rounds * self.responses > min(EXPLOITABILITY_SEEDS) and self.response_seed <= max(
                EXPLOITABILITY_SEEDS):
            raise ValueError(f"population config.response_seed: rounds' seeds {self.response_seed}… would reach "
                             f"the exploitability test's seeds {EXPLOITABILITY_SEEDS}")


def make_population_config(overrides: list[str] = ()) -> PopulationConfig:
    """The defaults ← `key=value` overrides (`train.KEY=VALUE` for the MAGRPO config)."""
    where = "population config"
    train = [item.removeprefix("train.") for item in overrides if item.startswith("train.")]
    table = fields.overrides([item for item in overrides if not item.startswith("train.")], PopulationConfig, where)
    cfg = fields.from_table(PopulationConfig, table, where)
    cfg.train = dict(cfg.train, **dict(item.split("=", 1) for item in train))
    pursuer_config(cfg, 0, cfg.init_policy, {"heuristic": 1})  # the MAGRPO overrides are checked here
    return cfg


def catch_rates(pursuer: str, evaders: list[str], n_pursuers: int, episodes: int, seed: int) -> dict[str, float]:
    """The pursuer's catch rate against each evader (deterministic, 60-step trials on `seed`'s seeds)."""
    wcfg = WorldConfig(n_pursuers=n_pursuers)
    rates = {}
    for name in evaders:
        world = PoolWorld(wcfg, episodes, make_evader(name))
        rollout(make_pursuer(pursuer, wcfg, name), world, episode_seeds(seed, episodes))
        rates[name] = float(world.captured.mean())
    return rates


def meta_strategy(rates: dict[str, float], uniform_share: float, slots: int) -> dict[str, int]:
    """Each pool member's turns of `slots` (module docstring, step 3): at least one each, the rest by
    largest remainder."""
    names = list(rates)
    loss = np.array([1.0 - rates[n] for n in names]) + 1e-9
    share = uniform_share / len(names) + (1.0 - uniform_share) * loss / loss.sum()
    extra = max(slots - len(names), 0) * share
    turns = 1 + np.floor(extra).astype(int)
    for i in np.argsort(-(extra - np.floor(extra)))[:max(slots - int(turns.sum()), 0)]:
        turns[i] += 1
    return dict(zip(names, map(int, turns)))


def interleave(turns: dict[str, int]) -> str:
    """The MAGRPO `evader` string: every member its turns, spread over the cycle rather than in runs."""
    order = sorted((k / count, name) for name, count in turns.items() for k in range(count))
    return "+".join(name for _, name in order)


def pursuer_config(cfg: PopulationConfig, round_: int, init_policy: str, turns: dict[str, int]):
    """Round k's MAGRPO config: the preset `robust`, its overrides, the pool at its shares, from π_k."""
    overrides = [f"{k}={v}" for k, v in cfg.train.items()]
    overrides += [f"evader={interleave(turns)}", f"init_policy={init_policy}", f"updates={cfg.updates}",
                  f"seed={cfg.seed * 1000 + round_}"]
    return magrpo.make_config("robust", overrides=overrides)


def response_config(cfg: PopulationConfig, round_: int, pursuer: str, j: int = 0) -> ddpg_evader.EvaderTrainConfig:
    """Round k's j-th best response: the exploitability test's recipe against the frozen π_k."""
    seed = cfg.response_seed + round_ * cfg.responses + j
    return ddpg_evader.make_evader_config([f"seed={seed}", f"steps={cfg.response_steps}", f"pursuers={pursuer}"])


def run_population(cfg: PopulationConfig, out: str | Path, progress: bool = True) -> list[dict]:
    """Run (or resume) the rounds into `out`; returns one row per round (ROUND_FIELDS)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps({"config": asdict(cfg), "code_version": code_version()},
                                                indent=2) + "\n")
    pool = list(cfg.base_evaders)
    pursuer, rows = str(cfg.init_policy), []
    for k in range(cfg.rounds):
        folder = out / f"round_{k}"
        folder.mkdir(exist_ok=True)
        exploits, graphs, response_cpu_s = [], [], 0.0
        for j in range(cfg.responses):
            # 1. a best response to π_k
            name = "response" if j == 0 else f"response_{j}"
            response_dir, graph = folder / name, folder / f"{name}.onnx"
            if not (response_dir / "evader.pt").exists():
                ddpg_evader.train_evader(response_config(cfg, k, pursuer, j), response_dir, progress=progress)
            if not graph.exists():
                export_evader(response_dir / "evader.pt", graph, eval_episodes=0)
            response = f"learned:{graph}"
            # 2. exploitability: π_k against it
            exploits.append(_cached(folder / f"exploit{name.removeprefix('response')}.json",
                                    lambda: _caught(pursuer, response, cfg, seed=70_000 + k * cfg.responses + j)))
            graphs.append(str(graph))
            response_cpu_s += _cpu_s(response_dir)
            pool.append(response)
        exploit = min(exploits, key=lambda e: e["rate"])  # the round's strongest best response
        # 3. the meta-strategy over the pool with the new members
        meta = _cached(folder / "meta.json", lambda: {"rates": catch_rates(
            pursuer, pool, 2, cfg.eval_episodes, seed=80_000 + k)})
        meta["turns"] = meta_strategy(meta["rates"], cfg.uniform_share, cfg.slots)
        (folder / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
        row = dict(round=k, pursuer=pursuer, response=";".join(graphs), response_catch=exploit["rate"],
                   response_ci_low=exploit["ci_low"], response_ci_high=exploit["ci_high"],
                   pool_mean_catch=float(np.mean(list(meta["rates"].values()))),
                   pool_min_catch=min(meta["rates"].values()), response_cpu_s=response_cpu_s,
                   pursuer_cpu_s="")
        if exploit["rate"] >= cfg.target:
            rows.append(row)
            break
        # 4. π_{k+1}: MAGRPO from π_k against the pool
        train_dir = folder / "pursuer"
        if not (train_dir / "policy.pt").exists():
            magrpo.train(pursuer_config(cfg, k, pursuer, meta["turns"]), train_dir, progress=progress)
        row["pursuer_cpu_s"] = _cpu_s(train_dir)
        rows.append(row)
        pursuer = str(train_dir / "policy.pt")
    with (out / "rounds.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, ROUND_FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    return rows


def exploitability(pursuer: str, out: str | Path, seeds=EXPLOITABILITY_SEEDS, steps: int = 20_000,
                   episodes: int = 500, progress: bool = True) -> list[dict]:
    """The exploitability test: for each seed a fresh DDPG evader trained `steps` lockstep steps against the
    frozen pursuer (as `shark-policy train-evader --fresh seed=S steps=… pursuers=PURSUER`), then the
    pursuer's catch rate against it on `episodes` fresh trials → one record per seed (OUT/seed_S/ keeps
    each evader; finished seeds are skipped)."""
    cfg = PopulationConfig(response_steps=steps, test_episodes=episodes, rounds=1)
    records = []
    for seed in seeds:
        folder = Path(out) / f"seed_{seed}"
        if not (folder / "evader.pt").exists():
            evader_cfg = ddpg_evader.make_evader_config([f"seed={seed}", f"steps={steps}", f"pursuers={pursuer}"])
            ddpg_evader.train_evader(evader_cfg, folder, resume=False, progress=progress)
        graph = folder / "evader.onnx"
        if not graph.exists():
            export_evader(folder / "evader.pt", graph, eval_episodes=0)
        record = _cached(folder / "caught.json", lambda: _caught(pursuer, f"learned:{graph}", cfg, seed=90_000 + seed))
        records.append(dict(record, seed=seed, response_cpu_s=_cpu_s(folder)))
    return records


def _caught(pursuer: str, evader: str, cfg: PopulationConfig, seed: int) -> dict:
    caught = round(catch_rates(pursuer, [evader], 2, cfg.test_episodes, seed)[evader] * cfg.test_episodes)
    low, high = wilson_interval(caught, cfg.test_episodes)
    return dict(pursuer=pursuer, evader=evader, episodes=cfg.test_episodes, seed=seed, successes=caught,
                rate=caught / cfg.test_episodes, ci_low=low, ci_high=high)


def _cached(path: Path, compute) -> dict:
    """The JSON at `path`, or compute it and write it there."""
    if path.exists():
        return json.loads(path.read_text())
    value = compute()
    path.write_text(json.dumps(value, indent=2) + "\n")
    return value


def _cpu_s(run: Path) -> float:
    """The CPU seconds a training run logged (the last row of its log.csv); 0 if none."""
    log = run / "log.csv"
    rows = list(csv.DictReader(log.open())) if log.exists() else []
    return float(rows[-1]["cpu_s"]) if rows else 0.0


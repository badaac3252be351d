"""The from-scratch design-choice table of docs/results.md: train each row's seeds, then evaluate them.

    python tools/scratch_ablation.py train [--rows ROW …] [--seeds 1 2] [--updates 100] [--stop-at 300]
    python tools/scratch_ablation.py eval  [--rows ROW …] [--seeds 1 2] [--episodes 1000] [--seed 2026]
    python tools/scratch_ablation.py curves [--rows ROW …] [--seeds 1 2] --png FILE
    python tools/scratch_ablation.py late   [--rows ROW …] [--seeds 1 2] [--from-update 725]

Each row is the `scratch` preset (models/magrpo.py) with one choice switched back (or on), or
the literal `paper` preset; runs go to runs/ablation/<row>/seed<k> and resume where they
stopped (checkpoints), so the grid can be run a piece at a time, several processes at once
(each on its own rows/seeds); `--stop-at N` stops each run after update N of its schedule (a
shorter budget on the preset's own schedules; the same command without it carries on). `eval`
runs each run's best.pt (chosen by its own periodic evaluations, on seeds disjoint from the
test seeds; a stopped run's is the best up to where it stopped) on `--episodes` trials of the
test seed against every evader and prints the table with 95 % Wilson intervals, the mean over
seeds and the CPU time of each run (log.csv's cpu_s); `--json` keeps every cell. `curves` plots
every run's periodic evaluations and training-episode captures against its CPU time. `late`
prints the mean of each run's periodic evaluations from `--from-update` on, per evader: the
plateau a run settles at, without the luck of picking its best evaluation (the adoption rule's
measure since 2026-12-19).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

# the recipe until 2026-12-15 13:00 UTC: one evader per update, best.pt every 50 updates on 200 trials
ONE_EVADER_PER_UPDATE = ["evader_turns=update", "eval_every=50", "eval_episodes=200"]
# the training evaders until 2026-12-19: flee / learned / random 40 / 40 / 20 %
FLEE_LEARNED_40_40 = "evader=heuristic+learned+heuristic+learned+random"
# the recipe 2026-12-15 23:00 UTC – 2026-12-18 23:55 UTC: 4 PPO epochs, 700 updates, the lr annealed to 0
FOUR_EPOCHS_700 = ["epochs=4", "updates=700", FLEE_LEARNED_40_40]
# the recipe until 2026-12-15 23:00 UTC: 500 updates at a constant lr, 4 epochs (every run of
# docs/results.md made before then but the 100-update design table)
CONSTANT_LR_500 = ["epochs=4", "updates=500", "anneal_lr=false", FLEE_LEARNED_40_40]
# the recipe until 2026-12-15 16:30 UTC: without the additions against the learned evader's orbit
ADDITIONS_OFF = ["encirclement_weight=0.0", "start_screen=0", "distance_lead=0.0", "discount=1.0"]


def constant_lr_500(*changes: str) -> tuple[str, list[str]]:
    """A row run on the recipe of 16:30–23:00 UTC (500 updates at a constant lr), with `changes`."""
    return "scratch", [*CONSTANT_LR_500, *changes]


def before_additions(*changes: str) -> tuple[str, list[str]]:
    """A row of the screen: the recipe without its additions against the orbit, with `changes`."""
    return constant_lr_500(*ADDITIONS_OFF, *changes)


ROWS = {
    # the literal paper preset: T = 25, one group, boundary term on, capturer credit, world-v1, lr 1e-3
    "paper": ("paper", []),
    # the fixed recipe
    "scratch": ("scratch", []),
    # each choice of the recipe switched back to the paper's
    "world_frame_obs": ("scratch", ["policy.observation=world-v1"]),
    "boundary_on": ("scratch", ["boundary_weight=1.0"]),
    "horizon_25": ("scratch", ["horizon=25"]),
    "capturer_credit": ("scratch", ["capture_credit=capturer"]),
    "nearest_distance": ("scratch", ["distance_reward=nearest"]),
    "evaders_by_update": ("scratch", ONE_EVADER_PER_UPDATE),
    "one_group": ("scratch", ["groups=1"]),
    "four_groups": ("scratch", ["groups=4"]),
    "noise_to_zero": ("scratch", ["noise_end=0.0"]),
    "uniform_rotation": ("scratch", ["evader=heuristic+random+learned"]),
    "episode_return": ("scratch", ["returns=episode", "discount=1.0"]),  # an episode return is undiscounted
    "no_learned_evader": ("scratch", ["evader=mixed"]),
    "one_minibatch": ("scratch", ["minibatches=1"]),
    "paper_lr": ("scratch", ["lr=1e-3"]),
    # the recipe before (docs/results.md): 4 groups, 1000 updates, noise to 0, the evaders in equal turns
    "previous_recipe": ("scratch", ["groups=4", "updates=1000", "noise_end=0.0", "evader=heuristic+random+learned",
                                    *ONE_EVADER_PER_UPDATE, "eval_every=100"]),
    # a reading the paper leaves open
    "applied_logp": ("scratch", ["action_logp=applied"]),
    # the recipe of 16:30–23:00 UTC (the final-recipe table's runs/g16/disc095_s*), and each of its
    # additions against the learned evader's orbit switched off
    "constant_lr_500": constant_lr_500(),
    "no_encirclement": constant_lr_500("encirclement_weight=0.0"),
    "no_hard_starts": constant_lr_500("start_screen=0"),
    "no_distance_lead": constant_lr_500("distance_lead=0.0"),
    # the reward-to-go undiscounted (the paper's sum; the recipe 16:30–18:00 UTC), or γ = 0.98 per 0.5 s step
    "no_discount": constant_lr_500("discount=1.0"),
    "discount_098": constant_lr_500("discount=0.98"),
    # candidates against that recipe's plateau vs the learned evader (docs/results.md; seed 1 first)
    "discount_090": constant_lr_500("discount=0.9"),
    "anneal_lr": constant_lr_500("anneal_lr=true"),  # lr 3e-4 → 0 over the 500 updates
    "encirclement_07": constant_lr_500("encirclement_weight=0.7"),
    "start_screen_8": constant_lr_500("start_screen=8"),
    # more of the training against the learned evader: flee / learned / random 30 / 60 / 10 % (the recipe's 40 / 40 / 20)
    "learned_heavy": constant_lr_500("evader=" + "+".join(["heuristic", "learned", "learned"] * 3 + ["random"])),
    # the hour the issue allows (500 updates took ~35 CPU min after the Mamba2 speed-up), lr annealed to 0:
    # the candidate that became `scratch` at 23:00 UTC (runs/cand/long_anneal), and its 700 updates alone
    "long_anneal": ("scratch", [*FOUR_EPOCHS_700, "anneal_lr=true"]),
    "constant_lr_700": ("scratch", [*FOUR_EPOCHS_700, "anneal_lr=false"]),
    # candidates against the 700-update recipe's swings vs the learned evader (docs/results.md; seed 1 first):
    # the evaluated and shipped policy a moving average of the weights (β = 0.98, ~50 updates), and the same
    # CPU hour spent on fresh episodes (2 PPO epochs instead of 4: 2.5 against 3.9 CPU s an update, measured;
    # the candidate that became `scratch` on 2026-12-18)
    "policy_average": ("scratch", [*FOUR_EPOCHS_700, "policy_average=0.98"]),
    "two_epochs": ("scratch", ["epochs=2", "updates=1100", FLEE_LEARNED_40_40]),
    # candidates against the 1100-update recipe's plateau vs the learned evader (docs/results.md; seed 1
    # first): half the training groups against it (flee / learned / random 33 / 50 / 17 %, the recipe's
    # 40 / 40 / 20; the candidate that became `scratch` on 2026-12-19), and twice the gradient steps on
    # the same episodes at about the same CPU (8 minibatches)
    "learned_half": ("scratch", ["evader=heuristic+learned+learned+heuristic+learned+random"]),
    "minibatches_8": ("scratch", ["minibatches=8", FLEE_LEARNED_40_40]),
    # the recipe before the evaders were mixed in every update (runs/y/g8_s*, shipped 2026-12-15 09:30)
    "before_mixing": before_additions(*ONE_EVADER_PER_UPDATE),
    # the screen (docs/results.md): the recipe before the additions, then one change each (seed 1, the
    # preset's budget, stopped by hand at 200–250 updates); all three at once is `no_discount`
    "before_additions": before_additions(),
    "encirclement": before_additions("encirclement_weight=0.35"),
    "hard_starts": before_additions("start_screen=4"),
    "correlated_noise": before_additions("noise_correlation=0.9"),
    "correlated_noise_095": before_additions("noise_correlation=0.95"),
    "unshared": before_additions("shared=false"),
    "sixteen_groups": before_additions("groups=16", "minibatches=8", "eval_every=15"),
    "groups_of_20": before_additions("group_size=20", "groups=4"),
    "horizon_120": before_additions("horizon=120", "updates=250", "eval_every=13"),
    "distance_lead_2": before_additions("distance_lead=2.0"),
    "distance_lead_4": before_additions("distance_lead=4.0"),
}
EVALUATED = ["random", "heuristic", "learned"]


def run_dir(root: Path, row: str, seed: int) -> Path:
    return root / row / f"seed{seed}"


def train_rows(args) -> None:
    import torch

    from sharkswarm.models.magrpo import make_config, train

    torch.set_num_threads(1)
    for row in args.rows:
        preset, overrides = ROWS[row]
        for seed in args.seeds:
            budget = [f"updates={args.updates}"] if args.updates and row != "paper" else []
            cfg = make_config(preset, overrides=[*overrides, *budget, f"seed={seed}"])
            out = run_dir(args.root, row, seed)
            stop_after = None
            if args.stop_at:  # the updates left to run up to --stop-at
                done = updates_done(out)
                if done >= args.stop_at:
                    print(f"{row} seed {seed}: {out} stopped at update {done}", flush=True)
                    continue
                stop_after = args.stop_at - done
            print(f"{row} seed {seed}: {out}", flush=True)
            train(cfg, out, progress=False, stop_after=stop_after)


def updates_done(out: Path) -> int:
    """The update a run's checkpoint was written after (0 without one)."""
    import torch

    from sharkswarm.models.magrpo import CHECKPOINT

    path = out / CHECKPOINT
    return torch.load(path, map_location="cpu", weights_only=False)["update"] if path.is_file() else 0


def eval_rows(args) -> None:
    from sharkswarm.models.evaluate import evaluate
    from sharkswarm.sim.world import WorldConfig

    cells = []
    print(f"best.pt of each run, {args.episodes} trials of seed {args.seed} per evader, 2 pursuers, 60 steps\n")
    print("| row | seed | " + " | ".join(f"vs {e}" for e in args.evaders) + " | updates | CPU min |")
    print("|---|---|" + "---|" * len(args.evaders) + "---|---|")
    for row in args.rows:
        per_seed = []
        for seed in args.seeds:
            out = run_dir(args.root, row, seed)
            if not (out / "best.pt").is_file():
                print(f"| {row} | {seed} | (no best.pt yet) |")
                continue
            rates = {}
            for evader in args.evaders:
                r, _ = evaluate(str(out / "best.pt"), evader, WorldConfig(), episodes=args.episodes, seed=args.seed)
                rates[evader] = (r.success_rate, r.ci_low, r.ci_high)
            last = list(csv.DictReader((out / "log.csv").open()))[-1]
            updates, cpu = int(last["update"]), float(last["cpu_s"]) / 60
            per_seed.append(rates)
            cells.append(dict(row=row, seed=seed, updates=updates, cpu_min=cpu, **{e: v for e, v in rates.items()}))
            print(f"| {row} | {seed} | " + " | ".join(f"{100 * p:.1f} % ({100 * lo:.1f}–{100 * hi:.1f})"
                                                      for p, lo, hi in rates.values()) + f" | {updates} | {cpu:.0f} |",
                  flush=True)
        if len(per_seed) > 1:
            means = [np.mean([s[e][0] for s in per_seed]) for e in args.evaders]
            print(f"| {row} | mean | " + " | ".join(f"**{100 * m:.1f} %**" for m in means) + " | | |")
    if args.json:
        Path(args.json).write_text(json.dumps(cells, indent=2) + "\n")


def late_means(log_csv: Path, from_update: int, evaders: list[str]) -> tuple[dict[str, float], int]:
    """The mean of the periodic evaluations at updates >= from_update, per evader, and how many there were."""
    rows = [r for r in csv.DictReader(log_csv.open())
            if int(r["update"]) >= from_update and all(r.get(f"eval_{e}") not in ("", None) for e in evaders)]
    if not rows:
        raise ValueError(f"{log_csv}: no periodic evaluation at update >= {from_update}")
    return {e: float(np.mean([float(r[f"eval_{e}"]) for r in rows])) for e in evaders}, len(rows)


def print_late(args) -> None:
    print(f"mean of the periodic evaluations from update {args.from_update} on\n")
    print("| row | seed | " + " | ".join(f"vs {e}" for e in args.evaders) + " | evaluations | updates | CPU min |")
    print("|---|---|" + "---|" * len(args.evaders) + "---|---|---|")
    for row in args.rows:
        per_seed = []
        for seed in args.seeds:
            log_csv = run_dir(args.root, row, seed) / "log.csv"
            if not log_csv.is_file():
                continue
            means, count = late_means(log_csv, args.from_update, args.evaders)
            last = list(csv.DictReader(log_csv.open()))[-1]
            per_seed.append(means)
            print(f"| {row} | {seed} | " + " | ".join(f"{100 * m:.2f} %" for m in means.values())
                  + f" | {count} | {last['update']} | {float(last['cpu_s']) / 60:.1f} |")
        if len(per_seed) > 1:
            print(f"| {row} | mean | " + " | ".join(f"**{100 * np.mean([s[e] for s in per_seed]):.2f} %**"
                                                    for e in args.evaders) + " | | | |")


def plot_curves(args) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [*(f"eval_{e}" for e in args.evaders), "success_rate"]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), sharey=True)
    runs = [(row, seed) for row in args.rows for seed in args.seeds if (run_dir(args.root, row, seed) / "log.csv").is_file()]
    for k, (row, seed) in enumerate(runs):
        style = dict(color=plt.cm.tab10(k % 10), ls="-" if k < 10 else "--")  # ten colours, then the same dashed
        rows = list(csv.DictReader((run_dir(args.root, row, seed) / "log.csv").open()))
        for ax, key in zip(axes, panels):
            pts = [(float(r["cpu_s"]) / 60, float(r[key])) for r in rows if r.get(key) not in ("", None)]
            if key == "success_rate":  # per update: a running mean over 25 updates
                y = np.convolve([p[1] for p in pts], np.ones(25) / 25, mode="valid")
                pts = list(zip([p[0] for p in pts][24:], y))
            if pts:
                marker = {} if key == "success_rate" else dict(marker="o", ms=3)
                ax.plot(*zip(*pts), lw=1, label=f"{row} seed {seed}", **marker, **style)
    for ax, key in zip(axes, panels):
        ax.set_title(key.replace("eval_", "periodic eval vs ").replace("heuristic", "flee")
                     .replace("success_rate", "training episodes that capture (25-update mean)"), fontsize=9)
        ax.set_xlabel("CPU minutes", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.png, dpi=90)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("command", choices=["train", "eval", "curves", "late"])
    parser.add_argument("--rows", nargs="+", choices=sorted(ROWS), default=list(ROWS), help="table rows")
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 2], help="training seeds")
    parser.add_argument("--updates", type=int, default=100,
                        help="MAGRPO updates per run (0: the preset's; the paper row always runs as written)")
    parser.add_argument("--stop-at", type=int, default=0,
                        help="train: stop each run after this update of its schedule (0: run it to the end)")
    parser.add_argument("--root", type=Path, default=Path("runs/ablation"), help="where the runs go")
    parser.add_argument("--episodes", type=int, default=1000, help="eval: trials per cell")
    parser.add_argument("--seed", type=int, default=2026, help="eval: the test trials' seed (not used in training)")
    parser.add_argument("--evaders", nargs="+", default=EVALUATED, help="eval: evaders")
    parser.add_argument("--json", help="eval: write every cell here")
    parser.add_argument("--png", help="curves: the figure to write")
    parser.add_argument("--from-update", type=int, default=725, help="late: the first update averaged")
    args = parser.parse_args()
    {"train": train_rows, "eval": eval_rows, "curves": plot_curves, "late": print_late}[args.command](args)


if __name__ == "__main__":
    main()

"""How a pursuer team's failures against an evader look: the escape statistics of docs/results.md.

    python benchmarks/escape_analysis.py --pursuer models/policies/m2grpo_scratch.pt --evader learned \
        --episodes 300 --seed 777 [--planner 8]

Runs the trials once at twice the evaluation's horizon and reads the capture rate at the horizon
from the same run (are the failures slow captures or escapes?), then for the trials not caught
by the horizon: where the evader and the pursuers are over
the last half of the episode (median distance from the pool centre, laps the evader swims round
the centre, the angle between the two nearest pursuers seen from the evader), and optionally the
privileged planner started from the first `--planner` failed starts. Validation seeds only: use a
seed that no test table uses.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from sharkswarm.models.evaluate import episode_seeds, evaluate, make_pursuer, rollout
from sharkswarm.sim.evaders import make_evader
from sharkswarm.sim.world import PoolWorld, WorldConfig


def escape_statistics(positions: np.ndarray, failed: np.ndarray, n_pursuers: int) -> dict[str, float]:
    """Medians over the last half of the failed trials; positions (T+1, B, R, 2), evader last."""
    half = positions[positions.shape[0] // 2:, failed]
    evader, pursuers = half[:, :, n_pursuers], half[:, :, :n_pursuers]
    bearing = pursuers - evader[:, :, None]
    distance = np.linalg.norm(bearing, axis=-1)
    nearest = np.argsort(distance, axis=-1)[..., :2]
    unit = np.take_along_axis(bearing, nearest[..., None], axis=2) / np.take_along_axis(
        distance, nearest, axis=2)[..., None]
    angle = np.degrees(np.arccos(np.clip((unit[:, :, 0] * unit[:, :, 1]).sum(-1), -1.0, 1.0)))
    turned = np.unwrap(np.arctan2(evader[..., 1], evader[..., 0]), axis=0)
    return {"evader_from_centre_m": float(np.median(np.linalg.norm(evader, axis=-1))),
            "pursuers_from_centre_m": float(np.median(np.linalg.norm(pursuers, axis=-1))),
            "evader_laps": float(np.median(np.abs(turned[-1] - turned[0]) / (2 * np.pi))),
            "pursuer_angle_deg": float(np.median(angle)),
            "nearest_gap_m": float(np.median(distance.min(axis=-1)))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pursuer", required=True, help="a pursuer spec as for shark-policy eval")
    parser.add_argument("--evader", default="learned")
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--seed", type=int, default=777, help="validation seed of the trials")
    parser.add_argument("--pursuers", type=int, default=2)
    parser.add_argument("--horizon", type=int, default=60, help="control steps (the evaluation's 60)")
    parser.add_argument("--planner", type=int, default=0, help="run the planner from this many failed starts")
    args = parser.parse_args()

    # one run at twice the horizon: its first `horizon` steps are the trials at the horizon
    config = WorldConfig(n_pursuers=args.pursuers, horizon=args.horizon)  # each pursuer gets its own layout
    longer, trials = evaluate(args.pursuer, args.evader, replace(config, horizon=2 * args.horizon), args.episodes,
                              args.seed)
    in_time = trials.captured & (trials.steps <= args.horizon)
    print(f"{args.pursuer} ×{args.pursuers} vs {args.evader}, {args.episodes} trials of seed {args.seed}: "
          f"{100 * in_time.mean():.1f} % in {args.horizon} steps, {100 * longer.success_rate:.1f} % in "
          f"{2 * args.horizon}")
    failed = np.flatnonzero(~in_time)
    if not len(failed):
        return
    stats = escape_statistics(trials.positions[: args.horizon + 1], failed, args.pursuers)
    print(f"{len(failed)} failures, medians over their last half: " + ", ".join(f"{k} {v:.2f}" for k, v in stats.items()))
    if args.planner:
        starts = episode_seeds(args.seed, args.episodes)[failed[: args.planner]]
        world = PoolWorld(config, len(starts), make_evader(args.evader))
        rollout(make_pursuer("planner", config, args.evader), world, starts)
        caught = world.capture_time[world.captured]
        print(f"planner from the first {len(starts)} failed starts: {int(world.captured.sum())} caught"
              + (f", in {caught.min():.1f}–{caught.max():.1f} s" if len(caught) else ""))


if __name__ == "__main__":
    main()

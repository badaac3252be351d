"""Success rates of the non-learning pursuers vs both evaders (the table in docs/results.md).

    python tools/eval_heuristics.py [--episodes 100] [--seed 0] [--teams 2 4]
"""

from __future__ import annotations

import argparse
from datetime import date

from sharkswarm.models.evaluate import HEURISTIC_PURSUERS, evaluate
from sharkswarm.sim.evaders import EVADERS
from sharkswarm.sim.world import WorldConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--teams", type=int, nargs="+", default=[2, 4])
    parser.add_argument("--horizon", type=int, default=WorldConfig.horizon)
    args = parser.parse_args()
    cfg0 = WorldConfig(horizon=args.horizon)
    print(f"{args.episodes} seeded trials each (seed {args.seed}), horizon {args.horizon} steps × {cfg0.dt} s, "
          f"{date.today()}")
    print("| pursuer | N | evader | success | 95 % CI | mean steps (s) to capture |\n|---|---|---|---|---|---|")
    for n in args.teams:
        config = WorldConfig(n_pursuers=n, horizon=args.horizon)
        for pursuer in HEURISTIC_PURSUERS:
            for evader in EVADERS:
                r, _ = evaluate(pursuer, evader, config, episodes=args.episodes, seed=args.seed)
                steps = "–" if r.mean_steps_to_capture is None else \
                    f"{r.mean_steps_to_capture:.1f} ({r.mean_seconds_to_capture:.1f})"
                print(f"| {pursuer} | {n} | {evader} | {100 * r.success_rate:.0f} % | "
                      f"{100 * r.ci_low:.0f}–{100 * r.ci_high:.0f} % | {steps} |")


if __name__ == "__main__":
    main()

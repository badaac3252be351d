"""Success rates of pursuers vs evaders as the markdown tables of docs/results.md.

    python tools/eval_table.py [--pursuer intercept pure_pursuit FILE …] [--evader random heuristic learned …]
                               [--episodes 1000] [--seed 0] [--teams 2 4] [--horizon 60] [--json out.json]

Defaults: the non-learning pursuers against every evader of sim/evaders.py. Every cell runs
the same seeded trials (deterministic policies), with the 95 % Wilson interval.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from datetime import date

from sharkswarm.models.evaluate import HEURISTIC_PURSUERS, evaluate
from sharkswarm.sim.evaders import EVADERS, check_evader
from sharkswarm.sim.world import WorldConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pursuer", nargs="+", default=list(HEURISTIC_PURSUERS),
                        help="pursuer specs as for shark-policy eval (heuristics, planner, policy files)")
    parser.add_argument("--evader", nargs="+", type=check_evader, default=sorted(EVADERS), help="evader policies")
    parser.add_argument("--episodes", type=int, default=100, help="trials per cell")
    parser.add_argument("--seed", type=int, default=0, help="seed of the trials' initial states")
    parser.add_argument("--teams", type=int, nargs="+", default=[2], help="team sizes")
    parser.add_argument("--horizon", type=int, default=WorldConfig.horizon, help="control steps per trial")
    parser.add_argument("--json", help="also write every cell's figures to this JSON file")
    args = parser.parse_args()
    cfg0 = WorldConfig(horizon=args.horizon)
    print(f"{args.episodes} seeded trials per cell (seed {args.seed}), horizon {args.horizon} steps × {cfg0.dt} s, "
          f"{date.today()}")
    print("| pursuer | N | evader | success | 95 % CI | mean steps (s) to capture |\n|---|---|---|---|---|---|")
    cells = []
    for n in args.teams:
        config = WorldConfig(n_pursuers=n, horizon=args.horizon)
        for pursuer in args.pursuer:
            for evader in args.evader:
                r, _ = evaluate(pursuer, evader, config, episodes=args.episodes, seed=args.seed)
                cells.append(asdict(r))
                steps = "–" if r.mean_steps_to_capture is None else \
                    f"{r.mean_steps_to_capture:.1f} ({r.mean_seconds_to_capture:.1f})"
                print(f"| {pursuer} | {n} | {evader} | {100 * r.success_rate:.1f} % | "
                      f"{100 * r.ci_low:.1f}–{100 * r.ci_high:.1f} % | {steps} |", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(cells, f, indent=2)


if __name__ == "__main__":
    main()

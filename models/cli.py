"""`shark-policy`: evaluate pursuers in the simulated pool (and, with the train extra, train them)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..sim.evaders import EVADERS, check_evader
from ..sim.world import WorldConfig
from . import evaluate as ev
from .onnx_policy import SHIPPED_PURSUER


def _world_config(args) -> WorldConfig:
    return WorldConfig(n_pursuers=args.pursuers, horizon=args.horizon)


def cmd_eval(args) -> int:
    config = _world_config(args)
    result, trials = ev.evaluate(args.pursuer, args.evader, config, episodes=args.episodes, seed=args.seed)
    print(result.summary())
    if args.json:
        ev.write_json(result, args.json)
    if args.plot:
        ev.plot_trajectories(trials, config, args.plot, title=result.summary())
    return 0


def cmd_demo(args) -> int:
    """One simulated pursuit with the best pursuer available; prints the outcome, writes a PNG."""
    config = _world_config(args)
    result, trials = ev.evaluate(args.pursuer, args.evader, config, episodes=1, seed=args.seed)
    outcome = (f"captured after {result.mean_seconds_to_capture:.1f} s" if result.successes
               else f"escaped for the whole {config.horizon * config.dt:.0f} s")
    name = Path(args.pursuer).name
    print(f"{name} ×{config.n_pursuers} vs {args.evader} evader (seed {args.seed}): {outcome}")
    ev.plot_trajectories(trials, config, args.out, max_episodes=1, title=f"{name} vs {args.evader}")
    print(f"trajectory written to {args.out}")
    return 0


def _training_module(name: str, threads: int = 0):
    """models/<name>.py, with torch on `threads` CPU threads (0: torch's default); ValueError without the
    train extra (torch, onnx)."""
    import importlib

    try:
        import torch

        module = importlib.import_module(f"{__package__}.{name}")
    except ImportError as err:
        raise ValueError(f"{name} needs torch and onnx (pip install 'sharkswarm[train]'): {err}")
    if threads:
        torch.set_num_threads(threads)
    return module


def cmd_train(args) -> int:
    """MAGRPO training (needs the train extra: torch)."""
    magrpo = _training_module("magrpo", args.threads)
    config = magrpo.make_config(args.preset, args.config, args.overrides)
    figures = magrpo.train(config, args.out, resume=not args.fresh, progress=not args.quiet)
    print(f"trained {figures['updates']} updates in {figures['wall_s']:.0f} s; policy: {args.out}/policy.pt, "
          f"best: {args.out}/best.pt, log: {args.out}/log.csv, curves: {args.out}/curves.png")
    return 0


def cmd_export(args) -> int:
    """The policy as a recurrent ONNX step graph with its model card (needs the train extra)."""
    card = _training_module("export").export_policy(args.checkpoint, args.out, pursuer_index=args.pursuer_index,
                         eval_episodes=args.eval_episodes, seed=args.seed)
    print(f"exported {card.variant} {card.role} policy to {args.out} (team sizes {card.team_sizes}, "
          f"dt {card.dt} s, history L = {card.history_length})")
    for evader, figures in card.evaluation.items():
        print(f"  vs {evader} evader: success {100 * figures['success_rate']:.0f} % "
              f"(95 % CI {100 * figures['ci_low']:.0f}–{100 * figures['ci_high']:.0f} %) "
              f"over {figures['episodes']} trials")
    return 0


def cmd_train_evader(args) -> int:
    """DDPG training of the learned evader (needs the train extra: torch)."""
    ddpg_evader = _training_module("ddpg_evader", args.threads)
    config = ddpg_evader.make_evader_config(args.overrides)
    figures = ddpg_evader.train_evader(config, args.out, resume=not args.fresh, progress=not args.quiet)
    print(f"trained {figures['steps']} steps in {figures['wall_s']:.0f} s; best mean capture rate "
          f"{100 * figures['best_capture_rate']:.1f} %; evader: {args.out}/best.pt, log: {args.out}/log.csv")
    return 0


def cmd_export_evader(args) -> int:
    """The learned evader as an ONNX graph with its model card (needs the train extra)."""
    card = _training_module("ddpg_evader").export_evader(args.evader_file, args.out, eval_episodes=args.eval_episodes, seed=args.seed)
    print(f"exported the learned evader to {args.out}")
    for pursuer, rate in card.evaluation.get("capture_rate", {}).items():
        print(f"  {pursuer} captures it in {100 * rate:.1f} % of {card.evaluation['episodes']} trials")
    return 0


def _add_world_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--evader", default="heuristic", type=check_evader,
                   help=f"evader policy: {', '.join(sorted(EVADERS))} (the shipped learned evader) or learned:FILE.onnx")
    p.add_argument("--pursuers", type=int, default=2, help="team size, 2–6")
    p.add_argument("--horizon", type=int, default=WorldConfig.horizon, help="control steps per episode")
    p.add_argument("--seed", type=int, default=0)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="shark-policy", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("eval", help="seeded trials: success rate (95 %% Wilson CI) and time to capture")
    p.add_argument("--pursuer", required=True, help=f"{', '.join(ev.HEURISTIC_PURSUERS)}, planner (privileged reference), "
                   "planner:FILE.pt (the planner continuing with that policy) or a policy file")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--json", help="write the figures as JSON here")
    p.add_argument("--plot", help="draw a few trials' trajectories to this PNG")
    _add_world_args(p)
    p.set_defaults(func=cmd_eval)
    p = sub.add_parser("demo", help="one simulated pursuit, printed and drawn")
    p.add_argument("--pursuer", default=str(SHIPPED_PURSUER) if SHIPPED_PURSUER.is_file() else "intercept",
                   help="pursuer policy (default: the best available, the shipped models/policies/pursuer.onnx)")
    p.add_argument("--out", default="demo.png", help="trajectory PNG")
    _add_world_args(p)
    p.set_defaults(func=cmd_demo)
    p = sub.add_parser("train", help="train the M²GRPO pursuers (MAGRPO, Mamba policy)")
    p.add_argument("--preset", default="default", help="paper, default or tiny")
    p.add_argument("--config", help="JSON or TOML file of config keys (applied over the preset)")
    p.add_argument("--out", required=True, help="run folder: log.csv, curves.png, checkpoint.pt, policy.pt")
    p.add_argument("--fresh", action="store_true", help="do not resume from OUT/checkpoint.pt")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (0: torch's default)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="config overrides, e.g. advantage=agent "
                   "policy.window=8")
    p.set_defaults(func=cmd_train)
    p = sub.add_parser("export", help="export a policy as a recurrent ONNX step graph with a model card")
    p.add_argument("checkpoint", help="policy file or training checkpoint (.pt)")
    p.add_argument("--out", required=True, help="the .onnx file to write")
    p.add_argument("--pursuer-index", type=int, default=0, help="which network of a per-pursuer policy")
    p.add_argument("--eval-episodes", type=int, default=100,
                   help="trials per evader measured on the exported graph for the model card (0: none)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_export)
    p = sub.add_parser("train-evader", help="train the learned evader (DDPG) against frozen pursuers")
    p.add_argument("--out", required=True, help="run folder: log.csv, checkpoint.pt, evader.pt, best.pt")
    p.add_argument("--fresh", action="store_true", help="do not resume from OUT/checkpoint.pt")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (0: torch's default)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE",
                   help="config overrides, e.g. pursuers=intercept+runs/x/best.pt steps=4000")
    p.set_defaults(func=cmd_train_evader)
    p = sub.add_parser("export-evader", help="export a learned evader as an ONNX graph with a model card")
    p.add_argument("evader_file", help="evader file (.pt from train-evader)")
    p.add_argument("--out", required=True, help="the .onnx file to write")
    p.add_argument("--eval-episodes", type=int, default=200,
                   help="trials per heuristic pursuer measured on the exported graph for the card (0: none)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_export_evader)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError) as err:
        print(f"shark-policy: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

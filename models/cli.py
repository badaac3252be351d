"""`shark-policy`: evaluate pursuers in the simulated pool (and, with the train extra, train them)."""

from __future__ import annotations

import json
import sys
from dataclasses import asdict
from importlib.metadata import entry_points
from pathlib import Path

import click

from ..cli import CONTEXT, Group, ListOption, run
from ..sim.evaders import EVADERS, HELD_OUT_EVADERS, check_evader
from ..sim.tracker_noise import MOCK_HIL
from ..sim.world import START_LAYOUTS, WorldConfig
from . import evaluate as ev
from .shipped import SHIPPED_PURSUER

EVADER_HELP = (f"evader policy: {', '.join(sorted(EVADERS))} (the shipped learned evader) or learned:FILE.onnx; "
               f"held out of training: {', '.join(HELD_OUT_EVADERS)}")
PURSUER_HELP = (f"{', '.join(ev.HEURISTIC_PURSUERS)}, planner (privileged reference), planner:FILE.pt (the planner "
                "continuing with that policy) or a policy file")
# One torch thread unless asked: torch's default (a thread per core) spins its idle threads, which on a
# shared or small machine costs several times the CPU of one thread for these small batches.
THREADS = click.option("--threads", type=int, default=1, show_default=True,
                       help="torch CPU threads (0: torch's default)")


def _evader(ctx, param, value):
    """check_evader as a click callback (one name or a tuple of them)."""
    try:
        return tuple(map(check_evader, value)) if isinstance(value, tuple) else check_evader(value)
    except ValueError as err:
        raise click.BadParameter(str(err)) from None


def _world_options(command):
    """--evader, --pursuers, --horizon, --seed and the world's options (_degradation_options): the simulated
    world of one evaluation."""
    for option in reversed([
            click.option("--evader", default="heuristic", callback=_evader, help=EVADER_HELP),
            click.option("--pursuers", type=int, default=2, show_default=True, help="team size, 2–6"),
            click.option("--horizon", type=int, default=WorldConfig.horizon, show_default=True,
                         help="control steps per episode"),
            click.option("--seed", type=int, default=0, show_default=True, help="seed of the trials")]):
        command = option(command)
    return _degradation_options(command)


def _degradation_options(command):
    """--start, --tracker-noise and --contact (docs/evaluation.md)."""
    for option in reversed([
            click.option("--start", "starts", cls=ListOption, type=click.Choice(START_LAYOUTS),
                         default=(WorldConfig.start,), show_default=True,
                         help="start layout (sim/world.py); table: several after one flag"),
            click.option("--tracker-noise", type=float, is_flag=False, flag_value=1.0, default=None, metavar="[SCALE]",
                         help="pursuers observe through the mock pool's measured tracker degradation "
                         "(sim/tracker_noise.py), its noise and dropout rate times SCALE (the flag alone: 1)"),
            click.option("--contact", is_flag=True, help="robots are bodies that cannot pass through each other")]):
        command = option(command)
    return command


def _world_config(pursuers: int, horizon: int, start: str, tracker_noise: float | None, contact: bool) -> WorldConfig:
    tracker = None if tracker_noise is None else MOCK_HIL.scaled(tracker_noise)
    return WorldConfig(n_pursuers=pursuers, horizon=horizon, start=start, tracker=tracker, contact=contact)


def _one_start(starts: tuple[str, ...]) -> str:
    if len(starts) != 1:
        raise click.BadParameter(f"one start layout here, got {list(starts)}", param_hint="--start")
    return starts[0]


def _training_options(command):
    """--out, --fresh, --threads, --quiet and the KEY=VALUE overrides of a training command."""
    for option in reversed([
            click.option("--fresh", is_flag=True, help="do not resume from OUT/checkpoint.pt"),
            THREADS,
            click.option("--quiet", is_flag=True, help="no progress bar"),
            click.argument("overrides", nargs=-1, metavar="[KEY=VALUE]...")]):
        command = option(command)
    return command


@click.group(cls=Group, context_settings=CONTEXT, help=__doc__)
def cli() -> None:
    pass


@cli.command("eval")
@click.option("--pursuer", required=True, help=PURSUER_HELP)
@click.option("--episodes", type=int, default=100, show_default=True, help="seeded trials")
@click.option("--json", "json_path", help="write the figures as JSON here")
@click.option("--plot", help="draw a few trials' trajectories to this PNG")
@THREADS
@_world_options
def cmd_eval(pursuer, episodes, json_path, plot, threads, evader, pursuers, horizon, seed, starts, tracker_noise,
             contact) -> None:
    """Seeded trials: success rate (95 % Wilson CI) and time to capture."""
    _torch_threads(threads, (pursuer,))
    config = _world_config(pursuers, horizon, _one_start(starts), tracker_noise, contact)
    result, trials = ev.evaluate(pursuer, evader, config, episodes=episodes, seed=seed)
    click.echo(result.summary())
    if json_path:
        ev.write_json(result, json_path)
    if plot:
        ev.plot_trajectories(trials, config, plot, title=result.summary())


@cli.command("table")
@click.option("--pursuer", "pursuer_specs", cls=ListOption, default=tuple(ev.HEURISTIC_PURSUERS),
              help="pursuers, several after one flag (default: the heuristics); as for eval --pursuer")
@click.option("--evader", "evaders", cls=ListOption, default=tuple(sorted(EVADERS)), callback=_evader,
              help="evaders, several after one flag (default: every one of sim/evaders.py)")
@click.option("--teams", cls=ListOption, type=int, default=(2,), help="team sizes, several after one flag")
@click.option("--episodes", type=int, default=100, show_default=True, help="trials per cell")
@click.option("--seed", type=int, default=0, show_default=True, help="seed of the trials")
@click.option("--horizon", type=int, default=WorldConfig.horizon, show_default=True, help="control steps per trial")
@click.option("--json", "json_path", help="also write every cell's figures to this JSON file")
@THREADS
@_degradation_options
def cmd_table(pursuer_specs, evaders, teams, episodes, seed, horizon, json_path, threads, starts, tracker_noise,
              contact) -> None:
    """Every pursuer against every evader as the markdown table of docs/results.md (95 % Wilson CI), at each
    start layout."""
    _torch_threads(threads, pursuer_specs)
    click.echo(f"{episodes} seeded trials per cell (seed {seed}), horizon {horizon} steps × {WorldConfig.dt} s")
    click.echo("| pursuer | N | start | evader | success | 95 % CI | mean steps (s) to capture |\n"
               "|---|---|---|---|---|---|---|")
    cells = []
    for n in teams:
        for start in starts:
            config = _world_config(n, horizon, start, tracker_noise, contact)
            for pursuer in pursuer_specs:
                for evader in evaders:
                    r, _ = ev.evaluate(pursuer, evader, config, episodes=episodes, seed=seed)
                    cells.append(asdict(r))
                    steps = "–" if r.mean_steps_to_capture is None else \
                        f"{r.mean_steps_to_capture:.1f} ({r.mean_seconds_to_capture:.1f})"
                    click.echo(f"| {pursuer} | {n} | {start} | {evader} | {100 * r.success_rate:.1f} % | "
                               f"{100 * r.ci_low:.1f}–{100 * r.ci_high:.1f} % | {steps} |")
    if json_path:
        Path(json_path).write_text(json.dumps(cells, indent=2) + "\n")


@cli.command("demo")
@click.option("--pursuer", default=str(SHIPPED_PURSUER) if SHIPPED_PURSUER.is_file() else "intercept",
              help="pursuer policy (default: the best available, the shipped models/policies/pursuer.onnx)")
@click.option("--out", default="demo.png", show_default=True, help="trajectory PNG")
@THREADS
@_world_options
def cmd_demo(pursuer, out, threads, evader, pursuers, horizon, seed, starts, tracker_noise, contact) -> None:
    """One simulated pursuit with the best pursuer available: prints the outcome, writes a PNG."""
    _torch_threads(threads, (pursuer,))
    config = _world_config(pursuers, horizon, _one_start(starts), tracker_noise, contact)
    result, trials = ev.evaluate(pursuer, evader, config, episodes=1, seed=seed)
    outcome = (f"captured after {result.mean_seconds_to_capture:.1f} s" if result.successes
               else f"escaped for the whole {config.horizon * config.dt:.0f} s")
    name = Path(pursuer).name
    click.echo(f"{name} ×{config.n_pursuers} vs {evader} evader (seed {seed}): {outcome}")
    ev.plot_trajectories(trials, config, out, max_episodes=1, title=f"{name} vs {evader}")
    click.echo(f"trajectory written to {out}")


def _torch_threads(threads: int, pursuers: tuple[str, ...] = ()) -> None:
    """torch on `threads` CPU threads (0: torch's default) — for every command if torch is its engine, else
    only when one of `pursuers` is a torch policy (.pt): ONNX graphs and heuristics run without torch."""
    if threads and (not pursuers or any(p.endswith(".pt") for p in pursuers)):
        try:
            import torch
        except ImportError:  # a .pt pursuer then fails with its own message (models/evaluate.py)
            return
        torch.set_num_threads(threads)


def _training_module(name: str, threads: int = 0):
    """models/<name>.py, with torch on `threads` CPU threads (_torch_threads); ValueError without the
    train extra (torch, onnx)."""
    import importlib

    try:
        module = importlib.import_module(f"{__package__}.{name}")
    except ImportError as err:
        raise ValueError(f"{name} needs torch and onnx (pip install 'sharkswarm[train]'): {err}")
    _torch_threads(threads)
    return module


@cli.command("train")
@click.option("--preset", default="default", show_default=True, help="paper, default, scratch or tiny")
@click.option("--config", "config_file", help="JSON or TOML file of config keys (applied over the preset)")
@click.option("--out", required=True, help="run folder: log.csv, curves.png, checkpoint.pt, policy.pt")
@_training_options
def cmd_train(preset, config_file, out, fresh, threads, quiet, overrides) -> None:
    """Train the M²GRPO pursuers (MAGRPO, Mamba policy; needs the train extra).

    OVERRIDES are config keys over the preset and the file, e.g. advantage=agent policy.window=8."""
    magrpo = _training_module("magrpo", threads)
    config = magrpo.make_config(preset, config_file, list(overrides))
    figures = magrpo.train(config, out, resume=not fresh, progress=not quiet)
    curves = f", curves: {out}/curves.png" if config.plot else ""
    click.echo(f"trained {figures['updates']} updates in {figures['wall_s']:.0f} s; policy: {out}/policy.pt, "
               f"best: {out}/best.pt, log: {out}/log.csv{curves}")


@cli.command("population")
@click.option("--out", required=True, help="run folder: config.json, rounds.csv, round_K/ (response, pursuer, figures)")
@THREADS
@click.option("--quiet", is_flag=True, help="no progress bars")
@click.argument("overrides", nargs=-1, metavar="[KEY=VALUE]...")
def cmd_population(out, threads, quiet, overrides) -> None:
    """Train the pursuers against a growing population of evaders: iterated best response (needs the train extra).

    Resumes in OUT. OVERRIDES are population config keys (models/population.py), e.g. rounds=4 updates=200,
    and train.KEY=VALUE for the MAGRPO config of every round (over the preset robust)."""
    population = _training_module("population", threads)
    rows = population.run_population(population.make_population_config(list(overrides)), out, progress=not quiet)
    for row in rows:
        click.echo(f"round {row['round']}: its strongest best response caught {100 * row['response_catch']:.1f} % "
                   f"(95 % CI {100 * row['response_ci_low']:.1f}–{100 * row['response_ci_high']:.1f} %), "
                   f"the pool {100 * row['pool_mean_catch']:.1f} % on average")


@cli.command("exploitability")
@click.option("--pursuer", required=True, help="the frozen pursuer: a policy file (.pt) or a heuristic")
@click.option("--out", required=True, help="folder: seed_S/ (each best response, its graph and figures)")
@click.option("--seeds", cls=ListOption, type=int, default=(77, 78, 79), show_default=True,
              help="one fresh best response per seed, several after one flag")
@click.option("--steps", type=int, default=20_000, show_default=True, help="DDPG lockstep steps of each")
@click.option("--episodes", type=int, default=500, show_default=True, help="trials against each")
@THREADS
@click.option("--quiet", is_flag=True, help="no progress bars")
def cmd_exploitability(pursuer, out, seeds, steps, episodes, threads, quiet) -> None:
    """How often the pursuer catches fresh DDPG evaders trained against it (needs the train extra)."""
    population = _training_module("population", threads)
    for r in population.exploitability(pursuer, out, seeds, steps, episodes, progress=not quiet):
        click.echo(f"seed {r['seed']}: caught {r['successes']}/{r['episodes']} = {100 * r['rate']:.1f} % "
                   f"(95 % CI {100 * r['ci_low']:.1f}–{100 * r['ci_high']:.1f} %)")


@cli.command("export")
@click.argument("checkpoint")
@click.option("--out", required=True, help="the .onnx file to write")
@click.option("--pursuer-index", type=int, default=0, show_default=True, help="which network of a per-pursuer policy")
@click.option("--eval-episodes", type=int, default=100, show_default=True,
              help="trials per evader measured on the exported graph for the model card (0: none)")
@click.option("--seed", type=int, default=0, show_default=True, help="seed of the model card's trials")
@THREADS
def cmd_export(checkpoint, out, pursuer_index, eval_episodes, seed, threads) -> None:
    """Export CHECKPOINT (a policy file or training checkpoint, .pt) as a recurrent ONNX step graph with
    its model card (needs the train extra)."""
    card = _training_module("export", threads).export_policy(checkpoint, out, pursuer_index=pursuer_index,
                                                             eval_episodes=eval_episodes, seed=seed)
    click.echo(f"exported {card.variant} {card.role} policy to {out} (team sizes {card.team_sizes}, "
               f"dt {card.dt} s, history L = {card.history_length})")
    for evader, figures in card.evaluation.items():
        click.echo(f"  vs {evader} evader: success {100 * figures['success_rate']:.0f} % "
                   f"(95 % CI {100 * figures['ci_low']:.0f}–{100 * figures['ci_high']:.0f} %) "
                   f"over {figures['episodes']} trials")


@cli.command("train-evader")
@click.option("--out", required=True, help="run folder: log.csv, checkpoint.pt, evader.pt, best.pt")
@_training_options
def cmd_train_evader(out, fresh, threads, quiet, overrides) -> None:
    """Train the learned evader (DDPG) against frozen pursuers (needs the train extra).

    OVERRIDES are config keys over the defaults, e.g. pursuers=intercept+runs/x/best.pt steps=4000."""
    ddpg_evader = _training_module("ddpg_evader", threads)
    config = ddpg_evader.make_evader_config(list(overrides))
    figures = ddpg_evader.train_evader(config, out, resume=not fresh, progress=not quiet)
    click.echo(f"trained {figures['steps']} steps in {figures['wall_s']:.0f} s; best mean capture rate "
               f"{100 * figures['best_capture_rate']:.1f} %; evader: {out}/best.pt, log: {out}/log.csv")


@cli.command("export-evader")
@click.argument("evader_file")
@click.option("--out", required=True, help="the .onnx file to write")
@click.option("--eval-episodes", type=int, default=200, show_default=True,
              help="trials per heuristic pursuer measured on the exported graph for the card (0: none)")
@click.option("--seed", type=int, default=0, show_default=True, help="seed of the model card's trials")
def cmd_export_evader(evader_file, out, eval_episodes, seed) -> None:
    """Export EVADER_FILE (a .pt from train-evader) as an ONNX graph with its model card (needs the train extra)."""
    card = _training_module("export").export_evader(evader_file, out, eval_episodes=eval_episodes, seed=seed)
    click.echo(f"exported the learned evader to {out}")
    for pursuer, rate in card.evaluation.get("capture_rate", {}).items():
        click.echo(f"  {pursuer} captures it in {100 * rate:.1f} % of {card.evaluation['episodes']} trials")


# sub-commands of the packages above this one (pyproject.toml's entry points, e.g. `experiment`)
for _plugin in entry_points(group="sharkswarm.shark_policy"):
    _plugin.load()(cli)


def main(argv: list[str] | None = None) -> int:
    return run(cli, argv, "shark-policy", (ValueError, FileNotFoundError))


if __name__ == "__main__":
    sys.exit(main())

"""`shark-runtime`: the pool computer's command line; a thin dispatcher onto vision/ and calibration/.

    shark-runtime calibrate intrinsics --images DIR_OR_VIDEO --out FILE
    shark-runtime calibrate pool --video FILE [--intrinsics FILE] --out FILE
    shark-runtime track --video FILE --calibration FILE --tracks-out tracks.csv [--annotated-out out.mp4]
    shark-runtime run (--mock | --config pool.toml) [--episodes N] [--out RUNDIR] [--realtime] [--foxglove [HOST:PORT]]
                      [--set SECTION.KEY=VALUE ...]
    shark-runtime node (supervisor | tracker | agent --robot ID | radio) --config pool.toml
    shark-runtime check --config pool.toml [--set SECTION.KEY=VALUE ...]
    shark-runtime replay RUNDIR [--speed X | --fast] [--start S] [--check]
    shark-runtime recover RUNDIR
    shark-runtime plot RUNDIR / render RUNDIR
    shark-runtime bench [--pursuers 6] [--frames 300]
    shark-runtime keys init --config pool.toml [--force]
    shark-runtime secure init --config pool.toml [--out DIR]

Errors (missing or corrupt input, wrong image size, refused calibration, bad config) are
printed as one line `shark-runtime: error: …` with exit status 2. The run commands live in
runtime/run/ (episodes.py the run loop; its pools hil/pool.py and live.py; standalone.py, bench.py),
runtime/record/ (replay.py, plots.py) and status.py beside this file; docs/runtime.md is the guide.
"""

from __future__ import annotations

import dataclasses
import math
import sys

import click

from sharkswarm.calibration import Calibration, CalibrationError
from sharkswarm.calibration.intrinsics import calibrate_intrinsics
from sharkswarm.calibration.pool import (CHECK_FRAMES, DEFAULT_CHECK_ERROR_PX, DEFAULT_MAX_ERROR_PX,
                                         DEFAULT_SEARCH_FRAMES, calibrate_pool, check_calibration)
from sharkswarm.cli import CONTEXT, Group, ListOption, run as run_group
from sharkswarm.vision.frames import FrameSourceError, open_source
from sharkswarm.vision.track_video import track_video



CONFIG_HELP = "pool TOML file (docs/runtime.md)"
SET_HELP = "override one config field, e.g. --set run.lockstep_timeout_s=2 (repeatable)"


def _version(ctx: click.Context, param, value: bool) -> None:
    """--version: the package version and the code's `git describe` (asked only when given)."""
    if not value or ctx.resilient_parsing:
        return
    from sharkswarm import __version__
    from sharkswarm.version import code_version

    click.echo(f"shark-runtime {__version__} (code {code_version()})")
    ctx.exit()


def _number(positive: bool):
    """A click callback: the option's value is a finite number, > 0 (`positive`) or >= 0."""
    def callback(ctx, param, value: float | None) -> float | None:
        if value is not None and not math.isfinite(value):
            raise click.BadParameter(f"must be finite, got {value}")
        if value is not None and (value <= 0 if positive else value < 0):
            raise click.BadParameter(f"must be {'>' if positive else '>='} 0, got {value:g}")
        return value
    return callback


@click.group(cls=Group, context_settings=CONTEXT)
@click.option("--version", is_flag=True, expose_value=False, is_eager=True, callback=_version,
              help="print the version (package and code) and exit")
def cli() -> None:
    """sharkswarm pool runtime"""


@cli.group("calibrate")
def calibrate() -> None:
    """Camera intrinsics and the pool mapping."""


@calibrate.command("intrinsics")
@click.option("--images", required=True, help="folder of images or a video file")
@click.option("--out", required=True, help="calibration file to write (.json or .toml)")
@click.option("--every", type=int, default=1, show_default=True, help="use every N-th frame")
def calibrate_intrinsics_command(images, out, every) -> None:
    """Intrinsics from ChArUco board images or a video."""
    with open_source(images) as source:
        calibration = calibrate_intrinsics(f for f in source if f.index % every == 0)
    calibration.save(out)
    i = calibration.intrinsics
    click.echo(f"intrinsics from {i.n_views} views: RMS reprojection error {i.rms_error_px:.3f} px → {out}")


@calibrate.command("pool")
@click.option("--video", required=True, help="video (or image folder) of the pool with the reference markers")
@click.option("--intrinsics", "intrinsics_file", help="calibration file with the camera's intrinsics")
@click.option("--out", required=True, help="calibration file to write (.json or .toml)")
@click.option("--frames", type=int, default=10, show_default=True, help="first frames to average")
@click.option("--search-frames", type=int, default=DEFAULT_SEARCH_FRAMES, show_default=True,
              help="frames to search for a reference marker hidden in the first ones")
@click.option("--max-error-px", type=float, default=DEFAULT_MAX_ERROR_PX, show_default=True,
              help="refuse above this per-marker RMS error (px)")
def calibrate_pool_command(video, intrinsics_file, out, frames, search_frames, max_error_px) -> None:
    """Image → pool mapping from reference markers 40–43."""
    intrinsics = Calibration.load(intrinsics_file) if intrinsics_file else None
    if intrinsics is not None and intrinsics.intrinsics is None:
        raise CalibrationError(f"{intrinsics_file} holds no intrinsics")
    with open_source(video) as source:
        calibration = calibrate_pool(source, intrinsics=intrinsics.intrinsics if intrinsics else None,
                                     n_frames=frames, max_error_px=max_error_px, search_frames=search_frames,
                                     image_size=intrinsics.image_size if intrinsics else None)
    calibration.save(out)
    p = calibration.pool
    click.echo(f"pool mapping: RMS error {p.rms_error_px:.3f} px ({1000 * p.rms_error_m:.1f} mm), per marker "
          + ", ".join(f"{m}: {e:.2f} px" for m, e in p.marker_errors_px.items()) + f" → {out}")


@cli.command("track")
@click.option("--video", required=True, help="video file (or image folder) of the pool")
@click.option("--calibration", "calibration_file", required=True, help="calibration file (calibrate pool)")
@click.option("--tracks-out", required=True, help="CSV of the tracks to write")
@click.option("--robots", cls=ListOption, type=int, help="robot ids in the video, several after one flag (marker "
              "id = robot id; default 0–6): the full frame is searched while one of them has no track")
@click.option("--max-calibration-error-px", type=float, default=DEFAULT_CHECK_ERROR_PX, show_default=True,
              help="refuse the video when its reference markers are further (RMS px) from where the "
                   "calibration puts them (0: no check)")
@click.option("--annotated-out", help="annotated video to write (optional)")
def track_command(video, calibration_file, tracks_out, robots, max_calibration_error_px, annotated_out) -> None:
    """Track robots in a video into a CSV."""
    from sharkswarm.vision.markers import MarkerConfig

    calibration = Calibration.load(calibration_file)
    markers = MarkerConfig(robot_of_marker={i: i for i in robots}) if robots else MarkerConfig()

    def check(frames):
        check_calibration(frames, calibration, markers, max_error_px=max_calibration_error_px,
                          what=f"video {video} (calibration {calibration_file})")
    with open_source(video) as source:
        tracker = track_video(source, calibration, tracks_out, annotated_out, markers=markers,
                              check=None if max_calibration_error_px <= 0 else (CHECK_FRAMES, check))
    s = tracker.stats
    unknown = ", ".join(f"{m}: {n}" for m, n in sorted(s.unknown_markers.items())) or "none"
    click.echo(f"{s.frames} frames, {s.sightings} robot sightings, {s.rejected} rejected by the gate "
          f"({s.reacquired} tracks re-acquired), unknown marker ids (sightings): {unknown} → {tracks_out}")


def _config(config_file, mock, pursuers, policy, evader, seed, overrides):
    """The pool config of `run`: the file, or the embedded mock pool with its flags; --set over either."""
    from ..config import ConfigError, load_config, mock_config

    chosen = {k: v for k, v in (("pursuer", policy), ("evader", evader)) if v}
    if config_file:
        if chosen:
            raise ConfigError("--policy/--evader apply to --mock without a config; set [policy] in the file")
        return load_config(config_file, overrides)
    if not mock:
        raise ConfigError("give --mock or --config pool.toml")
    return mock_config(pursuers, overrides, run={"seed": seed}, **({"policy": chosen} if chosen else {}))


@cli.command("run")
@click.option("--config", "config_file", help=CONFIG_HELP)
@click.option("--mock", is_flag=True, help="the embedded mock pool: mock camera, radio and world")
@click.option("--pursuers", type=int, default=2, show_default=True, help="--mock: pursuers (plus the evader)")
@click.option("--policy", help="--mock: pursuer ONNX graph (default: the shipped one)")
@click.option("--evader", help="--mock: the evader's policy: heuristic, random, learned (the shipped DDPG evader) "
              "or learned:FILE.onnx")
@click.option("--seed", type=int, default=0, show_default=True, help="--mock: seed of episode 0 (episode k: seed + k)")
@click.option("--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE", help=SET_HELP)
@click.option("--episodes", type=int, help="--mock: episodes (default: the config's run.episodes, 3)")
@click.option("--out", help="run folder to write (config, results, bus.mcap, camera video)")
@click.option("--realtime", is_flag=True, help="pace the mock pool (or a recorded camera video) to the wall clock")
@click.option("--without-radio", is_flag=True, help="--config: run even if the radio port does not open (the "
              "trial is marked as having no radio link)")
@click.option("--foxglove", is_flag=False, flag_value="", default=None, metavar="[HOST:PORT]",
              help="serve the run live to Foxglove over WebSocket (default 127.0.0.1:8765)")
def run_command(config_file, mock, pursuers, policy, evader, seed, overrides, episodes, out, realtime,
                without_radio, foxglove) -> None:
    """Run the swarm: a trial in the pool (--config) or mock episodes (--mock)."""
    import signal
    from pathlib import Path

    from ..run.episodes import Run
    from .status import EstopKeys, StatusBoard, StatusDisplay

    config = _config(config_file, mock, pursuers, policy, evader, seed, overrides)
    realtime = realtime or config.run.realtime
    config = dataclasses.replace(config, run=dataclasses.replace(config.run, realtime=realtime))
    out = Path(out) if out else None
    display: StatusDisplay | None = None

    def say(text: str) -> None:
        (display.print if display is not None else click.echo)(text)

    if foxglove is not None:
        from ..record.foxglove import parse_address

        foxglove_address = parse_address(foxglove)  # a bad address fails before anything starts
    run = Run(config, out, print_fn=say, without_radio=without_radio)
    session, supervisor = run.session, run.session.supervisor.supervisor
    if foxglove is not None:
        try:
            live = session.serve_foxglove(*foxglove_address)
        except Exception:
            run.close()
            raise
        click.echo(f"Foxglove: ws://{live.host}:{live.port} (Open connection → Foxglove WebSocket)")
    if config.is_mock:
        click.echo(f"mock pool: {len(run.team.pursuer_ids)} pursuers, {config.policy.evader} evader, "
              f"{config.camera.fps:g} fps {config.camera.width}x{config.camera.height}, "
              + ("paced to the wall clock" if realtime else "simulated clock, as fast as this machine allows"))
    else:
        click.echo(f"pool {config.pool.name!r}: {len(run.team.pursuer_ids)} pursuers, {config.policy.evader} evader; "
              f"camera {config.camera.source}, radio {config.radio.port}; bus {session.node_config.connect[0]}")
    board = StatusBoard({i: "evader" if i == run.team.evader_id else "pursuer" for i in run.team.ids})
    session.tracker.on_tracks = board.tracked
    session.radio.bridge.on_written = board.written
    display = StatusDisplay(lambda: board.snapshot(session.radio.bridge, supervisor,
                                                   lambda: session.rejections()["bus_messages"])).start()

    def estop(why: str) -> None:
        supervisor.estop(why)
        run.stop_requested = f"E-stop ({why})"
    previous = signal.signal(signal.SIGINT, lambda signum, frame: estop("Ctrl-C"))
    try:
        with EstopKeys(estop):
            run.run(episodes or config.run.episodes if config.is_mock else 1)  # the real pool: one trial
    finally:
        signal.signal(signal.SIGINT, previous)
        display.stop()
        display = None
        summary = run.close()
    if config.is_mock:
        click.echo(f"success: {summary['captured']}/{summary['episodes']} episodes captured "
              f"({100 * summary['success_rate']:.0f} %); ground truth (the simulator): {summary['ground_truth_captures']}")
    click.echo("supervisor interventions: " + (", ".join(f"{k}: {v}" for k, v in
                                                     summary["supervisor"]["interventions"].items()) or "none"))
    if out is not None:
        click.echo(f"run folder: {out}")


@cli.command("node")
@click.argument("kind", type=click.Choice(["supervisor", "tracker", "agent", "radio"]))
@click.option("--config", "config_file", required=True, help=CONFIG_HELP)
@click.option("--robot", type=int, help="agent: the robot id")
@click.option("--without-radio", is_flag=True, help="radio: run even if the port does not open")
def node_command(kind, config_file, robot, without_radio) -> None:
    """Run one node alone: a run split across computers (docs/runtime.md). KIND supervisor is the bus
    router and runs the episodes; the others connect to it.

    Once the node has stopped cleanly (every robot stopped, bus and port closed) the process ends at
    once: interpreter finalization (Zenoh's runtime, onnxruntime) can take longer than the second a
    node has to exit after SIGINT."""
    import os

    from ..config import load_config
    from ..run.standalone import run_node

    run_node(kind, load_config(config_file), robot, without_radio=without_radio,
             print_fn=click.echo)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


@cli.command("check")
@click.option("--config", "config_file", required=True, help=CONFIG_HELP)
@click.option("--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE", help=SET_HELP)
def check_command(config_file, overrides) -> None:
    """Validate a config, its files and devices, and the model card against it."""
    from ..nodes.agents import load_checked_policy
    from ..config import ConfigError, check_devices, load_config
    from ..run.live import check_camera_calibration
    from ..nodes.tracking import load_calibration

    config = load_config(config_file, overrides)
    try:
        policy = load_checked_policy(config)
        check_devices(config)
        load_calibration(config)
        if not config.is_mock:
            check_camera_calibration(config)  # the reference markers where the calibration puts them
    except (ConfigError, CalibrationError) as err:
        raise ConfigError(f"{config_file}: {err}") from None
    click.echo(f"{config_file}: OK — {len(config.pursuers)} pursuers, evader {config.evader.id} ({config.policy.evader}), "
          f"model {policy.path.name} (dt {policy.card.dt} s, team sizes {policy.card.team_sizes})")


@cli.command("replay")
@click.argument("run_dir")
@click.option("--speed", type=float, callback=_number(positive=True),
              help="X × the recorded rate (a positive number)")
@click.option("--fast", is_flag=True, help="as fast as possible (default)")
@click.option("--start", type=float, default=0.0, callback=_number(positive=False),
              help="seek: begin with the episode holding this camera time (s) and pace from it")
@click.option("--check", is_flag=True, help="exit 1 on a damaged recording or the first differing command")
def replay_command(run_dir, speed, fast, start, check) -> int:
    """Recorded frames of RUN_DIR (written by `run --out`) through tracker and agents; compare the commands."""
    from ..record.replay import replay

    if fast and speed is not None:
        raise click.UsageError("--speed and --fast exclude each other")
    report = replay(run_dir, speed=speed, start_s=start, check=check)
    click.echo(report.text())
    return 1 if check and not report.identical else 0


@cli.command("recover")
@click.argument("run_dir")
def recover_command(run_dir) -> None:
    """Rewrite a killed run's RUN_DIR/bus.mcap as a complete MCAP."""
    from pathlib import Path

    from ..record.recording import BUS_FILE, recover

    path = Path(run_dir) / BUS_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no recording in this run folder")
    done = recover(path)
    click.echo(f"{path}: complete, nothing to recover" if done is None else
          f"{path}: rewritten with the {done[0]} messages before the cut; the cut file is kept as {done[1].name}")


@cli.command("plot")
@click.argument("run_dir")
@click.option("--out", help="file to write (default RUN_DIR/plot.png)")
def plot_command(run_dir, out) -> None:
    """Tracked positions, x(t), y(t) and pursuer–evader distances of RUN_DIR (the paper's Figs. 8–9)."""
    from ..record.plots import plot

    click.echo(f"→ {plot(run_dir, out)}")


@cli.command("render")
@click.argument("run_dir")
@click.option("--out", help="file to write (default RUN_DIR/render.mp4)")
def render_command(run_dir, out) -> None:
    """Annotated video of RUN_DIR: R_c around each pursuer, yellow ≤ 0.5 m, red ≤ R_c (Fig. 7)."""
    from ..record.plots import render

    click.echo(f"→ {render(run_dir, out)}")


@cli.command("bench")
@click.option("--pursuers", type=int, default=6, show_default=True, help="pursuers in the mock pool")
@click.option("--frames", type=int, default=300, show_default=True, help="camera frames to time")
@click.option("--policy", help="pursuer ONNX graph (default: the shipped one)")
def bench_command(pursuers, frames, policy) -> None:
    """End-to-end latency p50/p99."""
    from ..run.bench import bench, report

    click.echo(report(bench(pursuers, frames, policy=policy or "")))


@cli.group("keys")
def keys() -> None:
    """RF link keys (docs/rf-protocol.md, "Keys")."""


@keys.command("init")
@click.option("--config", "config_file", required=True, help=CONFIG_HELP)
@click.option("--force", is_flag=True, help="replace existing keys (reload every robot)")
def keys_init_command(config_file, force) -> None:
    """Fresh per-robot keys into the config's radio.keys folder."""
    from ..config import load_config
    from .security import keys_init

    paths = keys_init(load_config(config_file), force=force)
    click.echo(f"RF keys for {len(paths)} robots → {paths[0].parent} (load robot-<id>.key into robot <id>'s firmware; "
          "keep the folder on the pool computer only)")


@cli.group("secure")
def secure() -> None:
    """Bus certificates and access control (docs/comms.md)."""


@secure.command("init")
@click.option("--config", "config_file", required=True, help=CONFIG_HELP)
@click.option("--out", help="folder (default: the config's bus.security_dir)")
def secure_init_command(config_file, out) -> None:
    """CA, one certificate per node and the ACL from the pool config."""
    from ..config import load_config
    from .security import secure_init

    folder = secure_init(load_config(config_file), out)
    click.echo(f"bus CA, node certificates and ACL → {folder} (docs/comms.md, \"Securing the bus\")")


def main(argv: list[str] | None = None) -> int:
    return run_group(cli, argv, "shark-runtime", (CalibrationError, FrameSourceError, OSError, ValueError,
                                                  TimeoutError))


if __name__ == "__main__":
    sys.exit(main())

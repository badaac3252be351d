"""`shark-runtime`: the pool computer's command line; a thin dispatcher onto vision/ and calibration/.

    shark-runtime calibrate intrinsics --images DIR_OR_VIDEO --out FILE
    shark-runtime calibrate pool --video FILE [--intrinsics FILE] --out FILE
    shark-runtime track --video FILE --calibration FILE --tracks-out tracks.csv [--annotated-out out.mp4]
    shark-runtime run (--mock | --config pool.toml) [--episodes N] [--out RUNDIR] [--realtime] [--foxglove [HOST:PORT]]
    shark-runtime check pool.toml
    shark-runtime replay RUNDIR [--speed X | --fast] [--start S] [--check]
    shark-runtime recover RUNDIR
    shark-runtime plot RUNDIR / render RUNDIR
    shark-runtime bench [--pursuers 6] [--frames 300]
    shark-runtime keys init --config pool.toml [--force]
    shark-runtime secure init --config pool.toml [--out DIR]

Errors (missing or corrupt input, wrong image size, refused calibration, bad config) are
printed as one line `shark-runtime: error: …` with exit status 2. The run commands live in
runtime/episodes.py (the run loop; mock.py and live.py its pools), status.py, replay.py, plots.py and bench.py; docs/runtime.md
is the guide.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys

from sharkswarm.calibration import Calibration, CalibrationError
from sharkswarm.calibration.intrinsics import calibrate_intrinsics
from sharkswarm.calibration.pool import (CHECK_FRAMES, DEFAULT_CHECK_ERROR_PX, DEFAULT_MAX_ERROR_PX,
                                         DEFAULT_SEARCH_FRAMES, calibrate_pool, check_calibration)
from sharkswarm.vision.frames import FrameSourceError, open_source
from sharkswarm.vision.track_video import track_video


def _calibrate_intrinsics(args) -> None:
    with open_source(args.images) as source:
        frames = (f for f in source if f.index % args.every == 0)
        calibration = calibrate_intrinsics(frames)
    calibration.save(args.out)
    i = calibration.intrinsics
    print(f"intrinsics from {i.n_views} views: RMS reprojection error {i.rms_error_px:.3f} px → {args.out}")


def _calibrate_pool(args) -> None:
    intrinsics = Calibration.load(args.intrinsics) if args.intrinsics else None
    if intrinsics is not None and intrinsics.intrinsics is None:
        raise CalibrationError(f"{args.intrinsics} holds no intrinsics")
    with open_source(args.video) as source:
        calibration = calibrate_pool(source, intrinsics=intrinsics.intrinsics if intrinsics else None,
                                     n_frames=args.frames, max_error_px=args.max_error_px,
                                     search_frames=args.search_frames,
                                     image_size=intrinsics.image_size if intrinsics else None)
    calibration.save(args.out)
    p = calibration.pool
    print(f"pool mapping: RMS error {p.rms_error_px:.3f} px ({1000 * p.rms_error_m:.1f} mm), per marker "
          + ", ".join(f"{m}: {e:.2f} px" for m, e in p.marker_errors_px.items()) + f" → {args.out}")


def _track(args) -> None:
    from sharkswarm.vision.markers import MarkerConfig

    calibration = Calibration.load(args.calibration)
    markers = MarkerConfig(robot_of_marker={i: i for i in args.robots}) if args.robots else MarkerConfig()

    def check(frames):
        check_calibration(frames, calibration, markers, max_error_px=args.max_calibration_error_px,
                          what=f"video {args.video} (calibration {args.calibration})")
    with open_source(args.video) as source:
        tracker = track_video(source, calibration, args.tracks_out, args.annotated_out, markers=markers,
                              check=None if args.max_calibration_error_px <= 0 else (CHECK_FRAMES, check))
    s = tracker.stats
    unknown = ", ".join(f"{m}: {n}" for m, n in sorted(s.unknown_markers.items())) or "none"
    print(f"{s.frames} frames, {s.sightings} robot sightings, {s.rejected} rejected by the gate "
          f"({s.reacquired} tracks re-acquired), "
          f"unknown marker ids (sightings): {unknown} → {args.tracks_out}")


def _config(args):
    from .config import ConfigError, load_config, mock_config

    policy = {k: v for k, v in (("pursuer", args.policy), ("evader", args.evader)) if v}
    overrides = {"policy": policy} if policy else {}
    if args.config:
        if overrides:
            raise ConfigError("--policy/--evader apply to --mock without a config; set [policy] in the file")
        return load_config(args.config)
    if not args.mock:
        raise ConfigError("give --mock or --config pool.toml")
    return mock_config(args.pursuers, run={"seed": args.seed}, **overrides)


def _run(args) -> None:
    import signal
    from pathlib import Path

    from .episodes import Run
    from .security import rejections
    from .status import EstopKeys, StatusBoard, StatusDisplay

    config = _config(args)
    realtime = args.realtime or config.run.realtime
    config = dataclasses.replace(config, run=dataclasses.replace(config.run, realtime=realtime))
    out = Path(args.out) if args.out else None
    display: StatusDisplay | None = None

    def say(text: str) -> None:
        (display.print if display is not None else print)(text)

    if args.foxglove is not None:
        from .foxglove import parse_address

        foxglove_address = parse_address(args.foxglove)  # a bad address fails before anything starts
    run = Run(config, out, print_fn=say, without_radio=args.without_radio)
    session, supervisor = run.session, run.session.supervisor.supervisor
    if args.foxglove is not None:
        try:
            live = session.serve_foxglove(*foxglove_address)
        except Exception:
            run.close()
            raise
        print(f"Foxglove: ws://{live.host}:{live.port} (Open connection → Foxglove WebSocket)")
    if config.is_mock:
        print(f"mock pool: {len(run.team.pursuer_ids)} pursuers, {config.policy.evader} evader, "
              f"{config.camera.fps:g} fps {config.camera.width}x{config.camera.height}, "
              + ("paced to the wall clock" if realtime else "simulated clock, as fast as this machine allows"))
    else:
        print(f"pool {config.pool.name!r}: {len(run.team.pursuer_ids)} pursuers, {config.policy.evader} evader; "
              f"camera {config.camera.source}, radio {config.radio.port}; bus {session.node_config.connect[0]}")
    board = StatusBoard({i: "evader" if i == run.team.evader_id else "pursuer" for i in run.team.ids})
    session.tracker.on_tracks = board.tracked
    session.radio.bridge.on_written = board.written
    display = StatusDisplay(lambda: board.snapshot(session.radio.bridge, supervisor,
                                                   lambda: rejections(session)["bus_messages"])).start()

    def estop(why: str) -> None:
        supervisor.estop(why)
        run.stop_requested = f"E-stop ({why})"
    previous = signal.signal(signal.SIGINT, lambda signum, frame: estop("Ctrl-C"))
    try:
        with EstopKeys(estop):
            run.run(args.episodes or config.run.episodes if config.is_mock else 1)  # the real pool: one trial
    finally:
        signal.signal(signal.SIGINT, previous)
        display.stop()
        display = None
        summary = run.close()
    if config.is_mock:
        print(f"success: {summary['captured']}/{summary['episodes']} episodes captured "
              f"({100 * summary['success_rate']:.0f} %); in the simulator: {summary['captured_in_simulator']}")
    print("supervisor interventions: " + (", ".join(f"{k}: {v}" for k, v in
                                                     summary["supervisor"]["interventions"].items()) or "none"))
    if out is not None:
        print(f"run folder: {out}")


def _check(args) -> None:
    from .agents import load_checked_policy
    from .config import ConfigError, check_devices, load_config
    from .live import check_camera_calibration
    from .tracking import load_calibration

    config = load_config(args.config)
    try:
        policy = load_checked_policy(config)
        check_devices(config)
        load_calibration(config)
        if not config.is_mock:
            check_camera_calibration(config)  # the reference markers where the calibration puts them
    except (ConfigError, CalibrationError) as err:
        raise ConfigError(f"{args.config}: {err}") from None
    print(f"{args.config}: OK — {len(config.pursuers)} pursuers, evader {config.evader.id} ({config.policy.evader}), "
          f"model {policy.path.name} (dt {policy.card.dt} s, team sizes {policy.card.team_sizes})")


def _node(args) -> None:
    """Run one node; once it has stopped cleanly (every robot stopped, bus and port closed) the process
    ends at once: interpreter finalization (Zenoh's runtime, onnxruntime) took 0.2–1.4 s on the loaded
    2-core machine, past the second a node has to exit after SIGINT."""
    import os

    from .config import load_config
    from .standalone import run_node

    run_node(args.kind, load_config(args.config), args.robot, without_radio=args.without_radio,
             print_fn=lambda text: print(text, flush=True))
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _replay(args) -> int:
    from .replay import replay

    speed = None if args.fast or args.speed is None else args.speed
    report = replay(args.run_dir, speed=speed, start_s=args.start, check=args.check)
    print(report.text())
    return 1 if args.check and not report.identical else 0


def _recover(args) -> None:
    from pathlib import Path

    from .recording import BUS_FILE, recover

    path = Path(args.run_dir) / BUS_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no recording in this run folder")
    done = recover(path)
    print(f"{path}: complete, nothing to recover" if done is None else
          f"{path}: rewritten with the {done[0]} messages before the cut; the cut file is kept as {done[1].name}")


def _plot(args) -> None:
    from .plots import plot

    print(f"→ {plot(args.run_dir, args.out)}")


def _render(args) -> None:
    from .plots import render

    print(f"→ {render(args.run_dir, args.out)}")


def _bench(args) -> None:
    from .bench import bench, report

    print(report(bench(args.pursuers, args.frames, policy=args.policy or "")))


def _keys_init(args) -> None:
    from .config import load_config
    from .security import keys_init

    paths = keys_init(load_config(args.config), force=args.force)
    print(f"RF keys for {len(paths)} robots → {paths[0].parent} (load robot-<id>.key into robot <id>'s firmware; "
          "keep the folder on the pool computer only)")


def _secure_init(args) -> None:
    from .config import load_config
    from .security import secure_init

    out = secure_init(load_config(args.config), args.out)
    print(f"bus CA, node certificates and ACL → {out} (docs/comms.md, \"Securing the bus\")")


def _add_config_args(p, episodes: bool = False) -> None:
    p.add_argument("--config", help="pool TOML file (docs/runtime.md)")
    p.add_argument("--mock", action="store_true", help="the embedded mock pool: mock camera, radio and world")
    p.add_argument("--pursuers", type=int, default=2, help="--mock: pursuers (default 2, plus the evader)")
    p.add_argument("--policy", help="--mock: pursuer ONNX graph (default: the shipped one)")
    p.add_argument("--evader", help="--mock: the evader's policy: heuristic, random, learned (the shipped "
                   "DDPG evader) or learned:FILE.onnx")
    p.add_argument("--seed", type=int, default=0, help="--mock: seed of episode 0 (episode k: seed + k)")


class _Version(argparse.Action):
    """--version: the package version and the code's `git describe` (asked only when given)."""

    def __init__(self, option_strings, dest, help=None):
        super().__init__(option_strings, dest, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from sharkswarm import __version__
        from sharkswarm.version import code_version

        print(f"shark-runtime {__version__} (code {code_version()})")
        parser.exit()


def _positive(text: str) -> float:
    value = _number(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _non_negative(text: str) -> float:
    value = _number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="shark-runtime", description="sharkswarm pool runtime")
    parser.add_argument("--version", action=_Version, help="print the version (package and code) and exit")
    commands = parser.add_subparsers(dest="command", required=True)

    calibrate = commands.add_parser("calibrate", help="camera intrinsics and the pool mapping")
    kinds = calibrate.add_subparsers(dest="kind", required=True)
    p = kinds.add_parser("intrinsics", help="intrinsics from ChArUco board images or a video")
    p.add_argument("--images", required=True, help="folder of images or a video file")
    p.add_argument("--out", required=True, help="calibration file to write (.json or .toml)")
    p.add_argument("--every", type=int, default=1, help="use every N-th frame (default 1)")
    p.set_defaults(func=_calibrate_intrinsics)
    p = kinds.add_parser("pool", help="image → pool mapping from reference markers 40–43")
    p.add_argument("--video", required=True, help="video (or image folder) of the pool with the reference markers")
    p.add_argument("--intrinsics", help="calibration file with the camera's intrinsics")
    p.add_argument("--out", required=True, help="calibration file to write (.json or .toml)")
    p.add_argument("--frames", type=int, default=10, help="first frames to average (default 10)")
    p.add_argument("--search-frames", type=int, default=DEFAULT_SEARCH_FRAMES,
                   help=f"frames to search for a reference marker hidden in the first ones (default {DEFAULT_SEARCH_FRAMES})")
    p.add_argument("--max-error-px", type=float, default=DEFAULT_MAX_ERROR_PX,
                   help=f"refuse above this per-marker RMS error (default {DEFAULT_MAX_ERROR_PX} px)")
    p.set_defaults(func=_calibrate_pool)

    p = commands.add_parser("track", help="track robots in a video into a CSV")
    p.add_argument("--video", required=True, help="video file (or image folder) of the pool")
    p.add_argument("--calibration", required=True, help="calibration file (calibrate pool)")
    p.add_argument("--tracks-out", required=True, help="CSV of the tracks to write")
    p.add_argument("--robots", type=int, nargs="+", help="robot ids in the video (marker id = robot id; "
                   "default 0–6): the full frame is searched while one of them has no track")
    p.add_argument("--max-calibration-error-px", type=float, default=DEFAULT_CHECK_ERROR_PX,
                   help="refuse the video when its reference markers are further (RMS px) from where the "
                        f"calibration puts them (default {DEFAULT_CHECK_ERROR_PX}; 0: no check)")
    p.add_argument("--annotated-out", help="annotated video to write (optional)")
    p.set_defaults(func=_track)

    p = commands.add_parser("run", help="run the swarm: a trial in the pool (--config) or mock episodes (--mock)")
    _add_config_args(p)
    p.add_argument("--episodes", type=int, help="--mock: episodes (default: the config's run.episodes, 3)")
    p.add_argument("--out", help="run folder to write (config, results, bus.mcap, camera video)")
    p.add_argument("--realtime", action="store_true",
                   help="pace the mock pool (or a recorded camera video) to the wall clock")
    p.add_argument("--without-radio", action="store_true",
                   help="--config: run even if the radio port does not open (the trial is marked as "
                        "having no radio link)")
    p.add_argument("--foxglove", nargs="?", const="", metavar="HOST:PORT",
                   help="serve the run live to Foxglove over WebSocket (default 127.0.0.1:8765)")
    p.set_defaults(func=_run)

    p = commands.add_parser("node", help="run one node alone: a run split across computers (docs/runtime.md)")
    p.add_argument("kind", choices=["supervisor", "tracker", "agent", "radio"],
                   help="supervisor: the bus router, runs the episodes; the others connect to it")
    p.add_argument("--config", required=True, help="pool TOML file (docs/runtime.md)")
    p.add_argument("--robot", type=int, help="agent: the robot id")
    p.add_argument("--without-radio", action="store_true", help="radio: run even if the port does not open")
    p.set_defaults(func=_node)

    p = commands.add_parser("check", help="validate a config, its files and devices, and the model card against it")
    p.add_argument("--config", required=True, help="pool TOML file (docs/runtime.md)")
    p.set_defaults(func=_check)

    p = commands.add_parser("replay", help="recorded frames through tracker and agents; compare the commands")
    p.add_argument("run_dir", help="run folder written by `run --out`")
    speed = p.add_mutually_exclusive_group()
    speed.add_argument("--speed", type=_positive, help="X × the recorded rate (a positive number)")
    speed.add_argument("--fast", action="store_true", help="as fast as possible (default)")
    p.add_argument("--start", type=_non_negative, default=0.0,
                   help="seek: begin with the episode holding this camera time (s) and pace from it")
    p.add_argument("--check", action="store_true",
                   help="exit 1 on a damaged recording or the first differing command")
    p.set_defaults(func=_replay)

    p = commands.add_parser("recover", help="rewrite a killed run's bus.mcap as a complete MCAP")
    p.add_argument("run_dir", help="the killed run's folder")
    p.set_defaults(func=_recover)

    for name, func, what, default in (
            ("plot", _plot, "tracked positions, x(t), y(t) and pursuer–evader distances (the paper's Figs. 8–9)",
             "RUNDIR/plot.png"),
            ("render", _render, "annotated video: R_c around each pursuer, yellow ≤ 0.5 m, red ≤ R_c (Fig. 7)",
             "RUNDIR/render.mp4")):
        p = commands.add_parser(name, help=what)
        p.add_argument("run_dir", help="run folder written by `run --out`")
        p.add_argument("--out", help=f"file to write (default {default})")
        p.set_defaults(func=func)

    p = commands.add_parser("bench", help="end-to-end latency p50/p99")
    p.add_argument("--pursuers", type=int, default=6, help="pursuers in the mock pool (default 6)")
    p.add_argument("--frames", type=int, default=300, help="camera frames to time (default 300)")
    p.add_argument("--policy", help="pursuer ONNX graph (default: the shipped one)")
    p.set_defaults(func=_bench)

    p = commands.add_parser("keys", help="RF link keys (docs/rf-protocol.md, \"Keys\")")
    keys = p.add_subparsers(dest="action", required=True)
    p = keys.add_parser("init", help="fresh per-robot keys into the config's radio.keys folder")
    p.add_argument("--config", required=True, help="pool TOML file (docs/runtime.md)")
    p.add_argument("--force", action="store_true", help="replace existing keys (reload every robot)")
    p.set_defaults(func=_keys_init)

    p = commands.add_parser("secure", help="bus certificates and access control (docs/comms.md)")
    secure = p.add_subparsers(dest="action", required=True)
    p = secure.add_parser("init", help="CA, one certificate per node and the ACL from the pool config")
    p.add_argument("--config", required=True, help="pool TOML file (docs/runtime.md)")
    p.add_argument("--out", help="folder (default: the config's bus.security_dir)")
    p.set_defaults(func=_secure_init)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        status = args.func(args) or 0
    except (CalibrationError, FrameSourceError, OSError, ValueError, TimeoutError) as exc:
        print(f"shark-runtime: error: {exc}", file=sys.stderr)
        return 2
    return status


if __name__ == "__main__":
    sys.exit(main())

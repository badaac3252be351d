"""`shark-runtime`: the pool computer's command line; a thin dispatcher onto vision/ and calibration/.

    shark-runtime calibrate intrinsics --images DIR_OR_VIDEO --out FILE
    shark-runtime calibrate pool --video FILE [--intrinsics FILE] --out FILE
    shark-runtime track --video FILE --calibration FILE --tracks-out tracks.csv [--annotated-out out.mp4]

Errors (missing or corrupt input, wrong image size, refused calibration) are printed as
one line `shark-runtime: error: …` with exit status 2.
"""

from __future__ import annotations

import argparse
import sys

from sharkswarm.calibration import Calibration, CalibrationError
from sharkswarm.calibration.intrinsics import calibrate_intrinsics
from sharkswarm.calibration.pool import DEFAULT_MAX_ERROR_PX, calibrate_pool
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
                                     image_size=intrinsics.image_size if intrinsics else None)
    calibration.save(args.out)
    p = calibration.pool
    print(f"pool mapping: RMS error {p.rms_error_px:.3f} px ({1000 * p.rms_error_m:.1f} mm), per marker "
          + ", ".join(f"{m}: {e:.2f} px" for m, e in p.marker_errors_px.items()) + f" → {args.out}")


def _track(args) -> None:
    calibration = Calibration.load(args.calibration)
    with open_source(args.video) as source:
        tracker = track_video(source, calibration, args.tracks_out, args.annotated_out)
    s = tracker.stats
    unknown = ", ".join(f"{m}: {n}" for m, n in sorted(s.unknown_markers.items())) or "none"
    print(f"{s.frames} frames, {s.sightings} robot sightings, {s.rejected} rejected by the gate, "
          f"unknown marker ids (sightings): {unknown} → {args.tracks_out}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="shark-runtime", description="sharkswarm pool runtime")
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
    p.add_argument("--max-error-px", type=float, default=DEFAULT_MAX_ERROR_PX,
                   help=f"refuse above this per-marker RMS error (default {DEFAULT_MAX_ERROR_PX} px)")
    p.set_defaults(func=_calibrate_pool)

    p = commands.add_parser("track", help="track robots in a video into a CSV")
    p.add_argument("--video", required=True)
    p.add_argument("--calibration", required=True)
    p.add_argument("--tracks-out", required=True)
    p.add_argument("--annotated-out")
    p.set_defaults(func=_track)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except (CalibrationError, FrameSourceError, OSError) as exc:
        print(f"shark-runtime: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

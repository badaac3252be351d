"""Track a recorded video (or any frame source) into a tracks CSV and an optional annotated video."""

from __future__ import annotations

from itertools import chain, islice
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from .frames import Frame, FrameSource, FrameSourceError
from .markers import MarkerConfig
from .track_log import TrackCsvWriter
from .tracker import TRACKING, PoolProjection, Track, Tracker, TrackerConfig

STATUS_COLOURS = {"tracking": (0, 200, 0), "coasting": (0, 200, 255), "lost": (0, 0, 255)}  # BGR


def annotate(image: np.ndarray, tracks: list[Track], calibration: PoolProjection) -> np.ndarray:
    """A BGR copy of `image` with each non-lost track's position, heading arrow, id and status."""
    out = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    for t in tracks:
        if t.status == "lost":
            continue
        tip = (t.x + 0.15 * np.cos(t.heading), t.y + 0.15 * np.sin(t.heading))
        (cx, cy), (tx, ty) = calibration.pool_to_image(np.array([[t.x, t.y], tip]))
        colour = STATUS_COLOURS[t.status]
        cv2.circle(out, (int(cx), int(cy)), 6, colour, 2, cv2.LINE_AA)
        cv2.arrowedLine(out, (int(cx), int(cy)), (int(tx), int(ty)), colour, 2, cv2.LINE_AA, tipLength=0.25)
        label = f"{t.robot_id} {t.status}" if t.status != TRACKING else str(t.robot_id)
        cv2.putText(out, label, (int(cx) + 10, int(cy) - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.7, colour, 2, cv2.LINE_AA)
    return out


def track_video(source: FrameSource, calibration: PoolProjection, tracks_out: str | Path,
                annotated_out: str | Path | None = None, config: TrackerConfig | None = None,
                markers: MarkerConfig | None = None,
                check: tuple[int, Callable[[list[Frame]], object]] | None = None) -> Tracker:
    """Track every frame of `source`; returns the tracker (its stats count unknown markers, rejections).

    check: (n, fn) — fn(first n frames) runs before anything is tracked or written and
    raises to refuse the video (calibration.pool.check_calibration: the reference markers
    where the calibration puts them). A source that fails mid-way (a truncated or corrupt
    file) raises after the rows of the frames before it are written.
    """
    calibration.check_image_size(source.image_size)
    tracker = Tracker(calibration, config, markers)
    frames = iter(source)
    if check is not None:
        head = list(islice(frames, check[0]))
        check[1](head)
        frames = chain(head, frames)
    writer = None
    try:
        with open(tracks_out, "w", newline="") as stream:
            log = TrackCsvWriter(stream)
            for frame in frames:
                tracks = tracker.update(frame)
                log.write(frame.index, frame.timestamp, tracks)
                if annotated_out is not None:
                    if writer is None:
                        fps = getattr(source, "fps", 30.0) or 30.0
                        writer = cv2.VideoWriter(str(annotated_out), cv2.VideoWriter_fourcc(*"mp4v"), fps,
                                                 source.image_size)
                        if not writer.isOpened():
                            raise FrameSourceError(f"cannot write annotated video {annotated_out}")
                    writer.write(annotate(frame.image, tracks, calibration))
    finally:
        if writer is not None:
            writer.release()
    return tracker

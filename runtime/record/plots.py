"""Figures of a run folder: trajectories and distances (`plot`), the annotated video (`render`)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from sharkswarm.comms import schemas

from ..config import load_config
from ..nodes.tracking import load_calibration
from .recording import BUS_FILE, CONFIG_FILE, read_frame_index, read_frames, read_messages

NEAR_M = 0.5  # m: yellow circle within this distance (red within the capture radius), as in the paper's Fig. 7
HOLD_S = 0.5  # s of camera time a circle keeps its alert colour (and an episode's last frame is held)


def _tracks(run_dir: Path) -> dict[int, schemas.Tracks]:
    return {m.frame: m for topic, m in read_messages(run_dir / BUS_FILE) if isinstance(m, schemas.Tracks)}


def plot(run_dir: str | Path, out: str | Path | None = None) -> Path:
    """Positions over time and pursuer–evader distances with the capture radius, one row per episode."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    config = load_config(run_dir / CONFIG_FILE)
    evader = config.evader.id
    tracks = _tracks(run_dir)
    episodes: dict[int, list[schemas.Tracks]] = {}
    for frame, _, episode in read_frame_index(run_dir):
        if frame in tracks:
            episodes.setdefault(episode, []).append(tracks[frame])
    # Per episode: the tracked paths, x(t) and y(t) (the paper's Fig. 8) and the pursuer–evader
    # distances against the capture radius (Fig. 9).
    fig, axes = plt.subplots(len(episodes), 4, figsize=(20, 4.5 * len(episodes)), squeeze=False)
    h = config.pool.half_size
    for row, (episode, series) in zip(axes, sorted(episodes.items())):
        t0 = series[0].stamp
        ids = sorted({p.robot_id for t in series for p in t.robots})
        for i in ids:
            pts = np.array([[t.stamp - t0, p.x, p.y] for t in series for p in t.robots if p.robot_id == i])
            label = f"{'evader' if i == evader else 'pursuer'} {i}"
            style = "r-" if i == evader else "-"
            row[0].plot(pts[:, 1], pts[:, 2], style, label=label)
            row[0].plot(*pts[0, 1:], "o", color=row[0].lines[-1].get_color())
            row[1].plot(pts[:, 0], pts[:, 1], style, label=label)
            row[2].plot(pts[:, 0], pts[:, 2], style, label=label)
            if i == evader:
                continue
            d = [(t.stamp - t0, np.hypot(a.x - b.x, a.y - b.y)) for t in series
                 for a in t.robots if a.robot_id == i for b in t.robots if b.robot_id == evader]
            if d:
                row[3].plot(*np.array(d).T, label=f"pursuer {i}")
        row[0].set(xlim=(-h, h), ylim=(-h, h), aspect="equal", title=f"episode {episode}: tracked positions",
                   xlabel="x (m)", ylabel="y (m)")
        row[1].set(ylim=(-h - 0.1, h + 0.1), title="x over time", xlabel="t (s)", ylabel="x (m)")
        row[2].set(ylim=(-h - 0.1, h + 0.1), title="y over time", xlabel="t (s)", ylabel="y (m)")
        row[3].axhline(config.pool.capture_radius, color="r", ls="--", label=f"capture {config.pool.capture_radius} m")
        row[3].axhline(NEAR_M, color="y", ls="--", label=f"imminent {NEAR_M} m")
        row[3].set(title="pursuer–evader distance", xlabel="t (s)", ylabel="distance (m)")
        for ax in row:
            ax.legend(fontsize=8)
    out = Path(out) if out else run_dir / "plot.png"
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def render(run_dir: str | Path, out: str | Path | None = None) -> Path:
    """Annotated video as the paper's Fig. 7: heading arrows, a circle of R_c around each pursuer,
    black, yellow while it is within NEAR_M of the evader, red within R_c; a colour is held for
    HOLD_S of camera time (and an episode's last frame for HOLD_S) so a capture stays visible.
    The clock is episode time, as in `plot` and the outcome lines."""
    run_dir = Path(run_dir)
    config = load_config(run_dir / CONFIG_FILE)
    calibration = load_calibration(config)
    evader, rc = config.evader.id, config.pool.capture_radius
    tracks = _tracks(run_dir)
    out = Path(out) if out else run_dir / "render.mp4"
    fps = config.camera.fps
    writer, episode, t0, previous = None, None, 0.0, None
    held: dict[int, tuple[int, float]] = {}  # pursuer → (alert level, camera time it was last reached)
    try:
        for frame, frame_episode in read_frames(run_dir):
            if frame_episode != episode:
                if previous is not None:  # hold the last episode's final frame
                    for _ in range(round(HOLD_S * fps)):
                        writer.write(previous)
                episode, t0, held = frame_episode, frame.timestamp, {}
            image = cv2.cvtColor(frame.image, cv2.COLOR_GRAY2BGR)
            if writer is None:
                writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), fps,
                                         (image.shape[1], image.shape[0]))
            t = tracks.get(frame.index)
            if t is not None:
                _annotate(image, t, calibration, evader, rc, held)
            cv2.putText(image, f"episode {episode}  t = {frame.timestamp - t0:.2f} s", (10, 24),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
            writer.write(image)
            previous = image
        if previous is not None:
            for _ in range(round(HOLD_S * fps)):
                writer.write(previous)
    finally:
        if writer is not None:
            writer.release()
    return out


def alert_level(distance: float, rc: float) -> int:
    """0: far, 1: capture imminent (≤ NEAR_M), 2: captured (≤ R_c) — the circle's black, yellow, red."""
    return 2 if distance <= rc else 1 if distance <= NEAR_M else 0


ALERT_COLOURS = {0: (0, 0, 0), 1: (0, 220, 255), 2: (0, 0, 255)}  # BGR: black, yellow, red
PURSUER_COLOURS = ((0, 200, 0), (255, 120, 0), (255, 0, 255), (0, 160, 255), (255, 255, 0), (128, 0, 255))


def _annotate(image, tracks: schemas.Tracks, calibration, evader: int, rc: float,
              held: dict[int, tuple[int, float]]) -> None:
    by_id = {p.robot_id: p for p in tracks.robots}
    e = by_id.get(evader)
    pursuers = sorted(i for i in by_id if i != evader)
    for p in tracks.robots:
        tip = (p.x + 0.2 * np.cos(p.heading), p.y + 0.2 * np.sin(p.heading))
        (cx, cy), (tx, ty) = calibration.pool_to_image(np.array([[p.x, p.y], tip]))
        colour = (60, 60, 255) if p.robot_id == evader else PURSUER_COLOURS[pursuers.index(p.robot_id) % 6]
        cv2.arrowedLine(image, (int(cx), int(cy)), (int(tx), int(ty)), colour, 2, cv2.LINE_AA, tipLength=0.3)
        cv2.putText(image, str(p.robot_id), (int(cx) + 8, int(cy) - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1)
        if p.robot_id == evader:
            continue
        level = 0 if e is None else alert_level(float(np.hypot(p.x - e.x, p.y - e.y)), rc)
        held_level, since = held.get(p.robot_id, (0, -np.inf))
        if tracks.stamp - since > HOLD_S:
            held_level = 0
        if level and level >= held_level:
            held[p.robot_id], held_level = (level, tracks.stamp), level
        shown = max(level, held_level)
        ring = np.array([[p.x + rc * np.cos(a), p.y + rc * np.sin(a)] for a in np.linspace(0, 2 * np.pi, 48)])
        cv2.polylines(image, [calibration.pool_to_image(ring).astype(np.int32)], True, ALERT_COLOURS[shown], 2,
                      cv2.LINE_AA)

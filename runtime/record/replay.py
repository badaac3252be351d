"""Deterministic replay: a run folder's recorded frames through tracker and agents (radio: a null sink).

The agents step on camera stamps only, so the same frames give the same commands; every
replayed command is compared, as it would cross the bus, with the recorded one of the same
robot and sequence number. `check=True` stops at the first difference. A replayed command
missing from the recording while a later one of its robot is there was made in the live run
too (its sequence number was used) but lost on the bus (publishers drop under congestion):
it is counted as `lost`, not as a difference. Likewise the agents see only the frames whose
Tracks the recording holds (the tracker sees every frame): a Tracks message dropped on the
bus reached no agent in the live run either.

A damaged recording (recording.recording_damage: a truncated video, an MCAP cut short or
corrupt, a frames.csv that disagrees with the video) is never identical: each problem is
reported naming the file. `start_s` seeks: replay begins with the episode that holds that
camera time (its earlier frames are needed for the agents' state) and paces from it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from sharkswarm.comms import schemas

from ..config import load_config
from ..nodes.agents import load_pursuer_policy, make_agents
from ..nodes.events import EpisodeStart
from ..nodes.team import Team
from ..nodes.tracking import Tracker, on_the_wire
from .recording import (BUS_FILE, CONFIG_FILE, RecordingError, check_policy, read_frame_index, read_frames,
                        read_messages, recording_damage)


@dataclass
class ReplayReport:
    frames: int = 0
    commands: int = 0
    matched: int = 0
    differences: list[str] = field(default_factory=list)
    missing: int = 0  # recorded commands that replay did not produce
    lost: int = 0  # made live (a later sequence number is recorded) but not in the recording
    undelivered: int = 0  # frames whose Tracks the recording lacks (the agents skip them)
    damaged: list[str] = field(default_factory=list)  # what is wrong with the recording, naming the file
    skipped: int = 0  # frames of the episodes before `start_s`

    @property
    def identical(self) -> bool:
        return not self.damaged and not self.differences and self.missing == 0 and self.commands > 0

    def text(self) -> str:
        if self.damaged:
            return "\n".join(["damaged recording:", *self.damaged])
        seek = f" (from frame {self.skipped})" if self.skipped else ""
        head = (f"replayed {self.frames} frames{seek}: {self.commands} commands, "
                f"{self.matched} identical to the recording")
        lost = [f"lost on the bus in the live run: {self.lost} commands, Tracks of {self.undelivered} frames"]
        lost = lost if self.lost or self.undelivered else []
        if self.identical:
            return "\n".join([head + " — every recorded command identical", *lost])
        tail = [f"{self.missing} recorded commands not reproduced"] if self.missing else []
        return "\n".join([head, *self.differences[:10], *tail, *lost])


def replay(run_dir: str | Path, speed: float | None = None, start_s: float = 0.0,
           check: bool = False) -> ReplayReport:
    """Replay `run_dir` from the episode holding camera time `start_s`; speed None: as fast as possible,
    else X × the recorded rate from start_s. ValueError for a bad speed or a start past the end."""
    if speed is not None and not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"--speed must be a positive number, got {speed}")
    run_dir = Path(run_dir)
    config = load_config(run_dir / CONFIG_FILE)
    check_policy(run_dir)
    report = ReplayReport(damaged=recording_damage(run_dir))
    if report.damaged and check:
        return report
    rows = read_frame_index(run_dir)
    if not math.isfinite(start_s) or start_s < 0 or (rows and start_s > rows[-1][1]):
        end = f"{rows[-1][1]:.2f} s" if rows else "no frames"
        raise ValueError(f"--start {start_s:g} s is outside the recording (camera time {rows[0][1] if rows else 0:.2f} "
                         f"… {end})")
    first_episode = next((e for _, t, e in rows if t >= start_s), None)
    policy = load_pursuer_policy(config)
    team = Team.from_config(config, config.pool.dt or policy.card.dt)
    tracker = Tracker.from_config(config)
    agents = make_agents(team, policy, config.evader_policy())
    recorded: dict[tuple[int, int], schemas.Command] = {}
    last_seq: dict[int, int] = {}  # robot → its highest recorded sequence number
    seeds: dict[int, int] = {}
    seq_before: dict[int, dict[int, int]] = {}  # episode → robot → its last sequence number before it
    tracked_frames: set[int] = set()  # frames whose Tracks crossed the bus
    try:
        messages = list(read_messages(run_dir / BUS_FILE))
    except RecordingError as err:
        report.damaged.append(str(err))
        return report
    for _, msg in messages:
        if isinstance(msg, schemas.Command):
            recorded[(msg.robot_id, msg.seq)] = msg
            last_seq[msg.robot_id] = max(msg.seq, last_seq.get(msg.robot_id, 0))
        elif isinstance(msg, schemas.Tracks):
            tracked_frames.add(msg.frame)
        elif isinstance(msg, schemas.Event) and EpisodeStart.of(msg) is not None:
            start = EpisodeStart.of(msg)
            seeds[start.episode] = start.seed
            seq_before.setdefault(start.episode, dict(last_seq))  # at its first START (it is repeated)
    episode, wall0, stamp0 = None, None, None
    first_stamp = None
    for frame, frame_episode in read_frames(run_dir):
        if frame_episode != first_episode and first_stamp is None:
            report.skipped += 1  # an episode before the one holding start_s
            continue
        if first_stamp is None:
            first_stamp = frame.timestamp
            for agent in agents:  # sequence numbers run on across episodes: continue from the recorded ones
                agent.seq = seq_before.get(first_episode, {}).get(agent.robot_id, 0)
        if frame_episode != episode:
            episode = frame_episode
            tracker.reset()
            for agent in agents:
                agent.reset(seeds.get(episode, 0))
        if speed is not None and frame.timestamp >= start_s:
            if wall0 is None:
                wall0, stamp0 = time.monotonic(), frame.timestamp
            time.sleep(max(0.0, wall0 + (frame.timestamp - stamp0) / speed - time.monotonic()))  # pacing
        tracks = on_the_wire(tracker.process(frame))
        report.frames += 1
        if frame.index not in tracked_frames:
            report.undelivered += 1
            continue
        for agent in agents:
            cmd = agent.on_tracks(tracks)
            if cmd is None:
                continue
            cmd = on_the_wire(cmd)
            report.commands += 1
            want = recorded.pop((cmd.robot_id, cmd.seq), None)
            if want == cmd:
                report.matched += 1
                continue
            if want is None and cmd.seq < last_seq.get(cmd.robot_id, 0):
                report.lost += 1
                continue
            report.differences.append(f"frame {frame.index} ({frame.timestamp:.3f} s), robot {cmd.robot_id} "
                                      f"command {cmd.seq}: replay ({cmd.omega:.6f} Hz, {cmd.offset:.6f} rad), "
                                      f"recorded {'none' if want is None else f'({want.omega:.6f} Hz, {want.offset:.6f} rad)'}")
            if check:
                return report
    last_stamp = frame.timestamp if report.frames else -1.0
    before = seq_before.get(first_episode, {})
    report.missing = sum(1 for c in recorded.values() if c.seq > before.get(c.robot_id, 0) and c.stamp <= last_stamp)
    return report

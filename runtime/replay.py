"""Deterministic replay: a run folder's recorded frames through tracker and agents (radio: a null sink).

The agents step on camera stamps only, so the same frames give the same commands; every
replayed command is compared, as it would cross the bus, with the recorded one of the same
robot and sequence number. `check=True` stops at the first difference. A replayed command
missing from the recording while a later one of its robot is there was made in the live run
too (its sequence number was used) but lost on the bus (publishers drop under congestion):
it is counted as `lost`, not as a difference. Likewise the agents see only the frames whose
Tracks the recording holds (the tracker sees every frame): a Tracks message dropped on the
bus reached no agent in the live run either.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from sharkswarm.comms import schemas

from .agents import load_pursuer_policy, make_agents
from .config import load_config
from .recording import BUS_FILE, CONFIG_FILE, read_frames, read_messages
from .events import EpisodeStart
from .team import Team
from .tracking import TrackerNode, on_the_wire


@dataclass
class ReplayReport:
    frames: int = 0
    commands: int = 0
    matched: int = 0
    differences: list[str] = field(default_factory=list)
    missing: int = 0  # recorded commands that replay did not produce
    lost: int = 0  # made live (a later sequence number is recorded) but not in the recording
    undelivered: int = 0  # frames whose Tracks the recording lacks (the agents skip them)

    @property
    def identical(self) -> bool:
        return not self.differences and self.missing == 0 and self.commands > 0

    def text(self) -> str:
        head = f"replayed {self.frames} frames: {self.commands} commands, {self.matched} identical to the recording"
        lost = [f"lost on the bus in the live run: {self.lost} commands, Tracks of {self.undelivered} frames"]
        lost = lost if self.lost or self.undelivered else []
        if self.identical:
            return "\n".join([head + " — every recorded command identical", *lost])
        tail = [f"{self.missing} recorded commands not reproduced"] if self.missing else []
        return "\n".join([head, *self.differences[:10], *tail, *lost])


def replay(run_dir: str | Path, speed: float | None = None, start_s: float = 0.0, check: bool = False,
           print_fn=print) -> ReplayReport:
    """Replay `run_dir`; speed None: as fast as possible, else X × the recorded rate from start_s."""
    run_dir = Path(run_dir)
    config = load_config(run_dir / CONFIG_FILE)
    policy = load_pursuer_policy(config)
    team = Team.from_config(config, config.pool.dt or policy.card.dt)
    tracker = TrackerNode.from_config(config)
    agents = make_agents(config, policy, team)
    recorded: dict[tuple[int, int], schemas.Command] = {}
    last_seq: dict[int, int] = {}  # robot → its highest recorded sequence number
    seeds: dict[int, int] = {}
    tracked_frames: set[int] = set()  # frames whose Tracks crossed the bus
    for topic, msg in read_messages(run_dir / BUS_FILE):
        if isinstance(msg, schemas.Command):
            recorded[(msg.robot_id, msg.seq)] = msg
            last_seq[msg.robot_id] = max(msg.seq, last_seq.get(msg.robot_id, 0))
        elif isinstance(msg, schemas.Tracks):
            tracked_frames.add(msg.frame)
        elif isinstance(msg, schemas.Event) and EpisodeStart.of(msg) is not None:
            start = EpisodeStart.of(msg)
            seeds[start.episode] = start.seed
    report = ReplayReport()
    episode, wall0, stamp0 = None, None, None
    for frame, frame_episode in read_frames(run_dir):
        if frame_episode != episode:
            episode = frame_episode
            tracker.reset()
            for agent in agents:
                agent.reset(seeds.get(episode, 0))
        if speed is not None and frame.timestamp >= start_s:
            if wall0 is None:
                wall0, stamp0 = time.monotonic(), frame.timestamp
            time.sleep(max(0.0, wall0 + (frame.timestamp - stamp0) / speed - time.monotonic()))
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
    report.missing = sum(1 for c in recorded.values() if c.stamp <= last_stamp)
    return report

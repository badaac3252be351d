"""The episode handshake's events, typed: an episode START and a node's READY for it.

The supervisor announces an episode with `EpisodeStart(episode, seed, run)` (a START event
for every robot; `run` tells one supervisor's episode 0 from a restarted one's) and repeats
it until every expected node has answered with `Ready(node, episode, run)`; a node resets on
the first START of an episode and acknowledges every START it sees, so a START lost to a
subscriber that was not yet connected is not an episode lost.
Both travel as bus Events; `of(event)` is the one place their text is read.
"""

from __future__ import annotations

from dataclasses import dataclass

from sharkswarm.comms import schemas
from sharkswarm.comms.schemas import EventKind

ALL = -1  # robot_id of an event for every robot


@dataclass(frozen=True)
class EpisodeStart:
    episode: int
    seed: int
    run: str = ""  # the announcing supervisor's run id

    def event(self, stamp: float) -> schemas.Event:
        return schemas.Event(stamp, EventKind.START, ALL, f"episode {self.episode} seed {self.seed} run {self.run}")

    @classmethod
    def of(cls, event: schemas.Event) -> "EpisodeStart | None":
        """The episode START an event announces, else None (a robot's START, another kind)."""
        if event.kind != EventKind.START or event.robot_id != ALL:
            return None
        words = event.text.split()
        if len(words) not in (4, 6) or words[0::2] != ["episode", "seed", "run"][:len(words) // 2]:
            return None
        try:
            return cls(int(words[1]), int(words[3]), words[5] if len(words) == 6 else "")
        except ValueError:
            return None


@dataclass(frozen=True)
class Ready:
    node: str
    start: EpisodeStart

    def event(self, stamp: float) -> schemas.Event:
        s = self.start
        return schemas.Event(stamp, EventKind.READY, ALL,
                             f"{self.node} ready for episode {s.episode} seed {s.seed} run {s.run}")

    @classmethod
    def of(cls, event: schemas.Event) -> "Ready | None":
        """The READY an event is, else None."""
        if event.kind != EventKind.READY:
            return None
        node, _, rest = event.text.partition(" ready for ")
        start = EpisodeStart.of(schemas.Event(event.stamp, EventKind.START, ALL, rest))
        return None if start is None or not node else cls(node, start)

"""Agents: tracks → observation → policy → CPG command, stepped by the camera's clock.

An agent steps when a Tracks message's camera stamp reaches its next control tick (the
model card's dt after the previous one; the first message of an episode is tick 0) and
uses that message's poses, so the same tracks give the same commands: no wall clock.
`PursuerAgent` runs the exported ONNX step graph (action μ, torch-free), building its
observation with sim/observation.py exactly as in training; `EvaderAgent` runs a sim
evader policy (heuristic, random or learned) on the world as the tracks show it (`TrackedWorld`).

The pursuers of a team share one model, so they share one `PursuerBatch`: the first agent
to reach a control tick steps every pursuer in one batched ONNX call and the others take
their row. An agent running alone (`shark-runtime node agent`) steps the same batch, so its
commands are bit-identical to the one-process run's and to replay's.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sharkswarm.comms import schemas
from sharkswarm.models.onnx_policy import OnnxPolicy
from sharkswarm.models.shipped import SHIPPED_PURSUER
from sharkswarm.sim.evaders import make_evader
from sharkswarm.sim.motion import action_to_command
from sharkswarm.sim.observation import pursuer_observations
from sharkswarm.sim.world import WorldConfig, WorldState

from ..config import ConfigError, RuntimeConfig
from .team import Team, team_arrays

TICK_TOLERANCE = 1e-6  # s: a stamp this close below a tick counts as reaching it


def default_policy_path() -> Path:
    """The shipped pursuer graph inside the installed package."""
    return SHIPPED_PURSUER


def load_pursuer_policy(config: RuntimeConfig) -> OnnxPolicy:
    """The configured (or shipped) pursuer graph; ConfigError naming the path if it is missing or bad."""
    path = config.path(config.policy.pursuer) if config.policy.pursuer else default_policy_path()
    if not path.is_file():
        where = "policy.pursuer" if config.policy.pursuer else "the shipped pursuer policy (policy.pursuer unset)"
        raise ConfigError(f"{where}: {path} does not exist; export one with `shark-policy export` "
                          "or set policy.pursuer in the config")
    try:
        return OnnxPolicy(path)
    except ValueError as err:
        raise ConfigError(f"policy.pursuer: {err}") from None


def load_checked_policy(config: RuntimeConfig) -> OnnxPolicy:
    """load_pursuer_policy, and ConfigError if its model card does not fit the config."""
    policy = load_pursuer_policy(config)
    differences = model_differences(policy, config)
    if differences:
        raise ConfigError(f"the model card of {policy.path} does not fit the config: " + "; ".join(differences))
    return policy


def model_differences(policy: OnnxPolicy, config: RuntimeConfig) -> list[str]:
    """What in the config does not fit the model card (empty: it fits)."""
    card = policy.card
    pursuer = config.pursuers[0].motion_profile(config.base_dir).to_dict()
    out = card.differences(dt=config.pool.dt, n_pursuers=len(config.pursuers), motion_profile=pursuer,
                           role="pursuer")
    for r in config.pursuers[1:]:
        if r.motion_profile(config.base_dir).to_dict() != pursuer:
            out.append(f"robot {r.id}: pursuers with different motion profiles cannot share one model")
    dt = config.pool.dt or card.dt
    if config.safety.max_command_rate_hz < 1.0 / dt - 1e-9:
        out.append(f"safety.max_command_rate_hz: {config.safety.max_command_rate_hz:g} Hz is below the control "
                   f"rate {1.0 / dt:g} Hz (dt = {dt} s): the radio bridge would drop the policy's commands")
    return out


class ControlTicks:
    """Control ticks t0 + k·dt from camera stamps, t0 the first stamp after reset()."""

    def __init__(self, dt: float):
        self.dt = dt
        self.reset()

    def reset(self) -> None:
        self.origin: float | None = None
        self.count = 0

    def due(self, stamp: float) -> bool:
        return self.origin is None or stamp >= self.origin + self.count * self.dt - TICK_TOLERANCE

    def advance(self, stamp: float) -> None:
        """Mark the tick at or before `stamp` done (skips ticks missed by a stamp gap)."""
        if self.origin is None:
            self.origin = stamp
        while self.origin + self.count * self.dt <= stamp + TICK_TOLERANCE:
            self.count += 1


class Agent:
    """Base: one robot's commands from tracks at its control ticks."""

    def __init__(self, team: Team, robot_id: int, dt: float):
        self.team, self.robot_id = team, robot_id
        self.profile = team.profile(robot_id)
        self.ticks = ControlTicks(dt)
        self.seq = 0
        self.skipped = 0  # due ticks without a command (a robot not in the tracks, or too late for the batch)

    def reset(self, seed: int = 0) -> None:
        self.ticks.reset()

    def on_tracks(self, tracks: schemas.Tracks) -> schemas.Command | None:
        """The command for this message if it reaches a control tick and holds every robot, else None."""
        if not self.ticks.due(tracks.stamp):
            return None
        arrays = team_arrays(tracks, self.team)
        if arrays is None:
            self.skipped += 1
            return None
        action = self.act(tracks.stamp, *arrays)
        self.ticks.advance(tracks.stamp)
        if action is None:
            self.skipped += 1
            return None
        omega, offset = action_to_command(action, self.profile.max_frequency, self.profile.max_offset)
        self.seq += 1
        return schemas.Command(tracks.stamp, self.robot_id, self.seq, float(omega), float(offset))

    def act(self, stamp: float, pos: np.ndarray, vel: np.ndarray, heading: np.ndarray) -> np.ndarray | None:
        """The action (2,) at the control tick `stamp`; None if it can no longer be had."""
        raise NotImplementedError


class PursuerBatch:
    """Every pursuer of a team stepped in one batched ONNX call per control tick.

    Results are kept for the last `keep` ticks, by (episode, camera stamp), so each agent takes
    its row of the tick it is at (an episode may start at the stamp the last one ended on); the
    recurrent state restarts at the first tick of an episode.
    """

    def __init__(self, team: Team, policy: OnnxPolicy, keep: int = 4):
        self.team, self.policy, self.keep = team, policy, keep
        self.state = policy.initial_state(team.n_pursuers)
        self.episode: int | None = None  # of the recurrent state
        self.actions: OrderedDict[tuple[int, float], np.ndarray] = OrderedDict()  # (episode, stamp) → μ (N, 2)
        self._lock = threading.Lock()

    def step(self, episode: int, stamp: float, pos, vel, heading) -> np.ndarray | None:
        """μ (N, 2) of every pursuer at the tick `stamp` of the agents' `episode`-th episode (counted
        by their resets); None for a tick older than the kept ones."""
        key = (episode, stamp)
        with self._lock:
            if key in self.actions:
                return self.actions[key]
            if episode != self.episode:
                self.state, self.episode = self.policy.initial_state(self.team.n_pursuers), episode
            elif self.actions and key < next(reversed(self.actions)):
                return None
            obs = pursuer_observations(pos, vel, heading, self.team.n_pursuers, self.policy.layout)[0]
            mu, _, self.state = self.policy.step(obs, self.state)
            self.actions[key] = mu.astype(np.float64)
            while len(self.actions) > self.keep:
                self.actions.popitem(last=False)
            return self.actions[key]


class PursuerAgent(Agent):
    """A pursuer on the exported graph (observation in its card's layout, sim/observation.py; action μ): its row of the batch."""

    def __init__(self, team: Team, robot_id: int, batch: PursuerBatch):
        super().__init__(team, robot_id, batch.policy.card.dt)
        self.batch = batch
        self.slot = team.index(robot_id)
        self.episodes = 0  # resets so far: the batch's episode key

    def reset(self, seed: int = 0) -> None:
        super().reset(seed)
        self.episodes += 1

    def act(self, stamp, pos, vel, heading) -> np.ndarray | None:
        mu = self.batch.step(self.episodes, stamp, pos, vel, heading)
        return None if mu is None else mu[self.slot]


class EvaderAgent(Agent):
    """The evader robot on a sim evader policy (heuristic, random or learned), seeded per episode."""

    def __init__(self, team: Team, policy_name: str, dt: float):
        super().__init__(team, team.evader_id, dt)
        self.policy = make_evader(policy_name)
        trained_dt = getattr(self.policy, "card", {}).get("dt", dt)  # a learned evader's model card
        if abs(trained_dt - dt) > 1e-9:
            raise ValueError(f"the learned evader was trained at dt = {trained_dt} s, the pool runs at {dt} s")
        self.reset(0)

    def reset(self, seed: int = 0) -> None:
        super().reset(seed)
        self.policy.reset(1, np.array([seed], dtype=np.uint64), self.team.world)

    def act(self, stamp, pos, vel, heading) -> np.ndarray:
        return np.asarray(self.policy.act(TrackedWorld.of(self.team.world, pos, vel, heading)), dtype=np.float64)[0]


@dataclass(frozen=True)
class TrackedWorld:
    """The pool as one frame's tracks show it, as an evader policy reads a world (sim/evaders.py `act(world)`:
    its `config` and `state`). The tracks give positions, headings and velocities; the forward speed is
    the velocity along the heading; the yaw rate is not observed (0)."""

    config: WorldConfig
    state: WorldState
    batch_size: int = 1

    @classmethod
    def of(cls, config: WorldConfig, pos: np.ndarray, vel: np.ndarray, heading: np.ndarray) -> "TrackedWorld":
        """From world-order arrays pos (1, R, 2), vel (1, R, 2), heading (1, R) (team.team_arrays)."""
        speed = vel[..., 0] * np.cos(heading) + vel[..., 1] * np.sin(heading)
        return cls(config, WorldState(pos=pos, heading=heading, speed=speed, yaw_rate=np.zeros(heading.shape),
                                      vel=vel))


def make_agents(team: Team, policy: OnnxPolicy, evader: str) -> list[Agent]:
    """One agent per robot in world order: pursuers on one batch of `policy`, the evader on the evader policy
    `evader` (config.evader_policy())."""
    batch = PursuerBatch(team, policy)
    return [agent_of(team, i, batch, evader) for i in team.ids]


def agent_of(team: Team, robot: int, batch: PursuerBatch, evader: str) -> Agent:
    """Robot `robot`'s agent: its row of the pursuers' batch, or the evader on the policy `evader`."""
    return evader_agent(team, evader, batch.policy.card.dt) if robot == team.evader_id else PursuerAgent(team, robot, batch)


def evader_agent(team: Team, evader: str, dt: float) -> "EvaderAgent":
    """The evader robot's agent on the policy `evader`; ConfigError naming policy.evader if it cannot run."""
    try:
        return EvaderAgent(team, evader, dt)
    except (ValueError, FileNotFoundError) as err:
        raise ConfigError(f"policy.evader: {err}") from None

"""Agents: tracks → observation → policy → CPG command, stepped by the camera's clock.

An agent steps when a Tracks message's camera stamp reaches its next control tick (the
model card's dt after the previous one; the first message of an episode is tick 0) and
uses that message's poses, so the same tracks give the same commands: no wall clock.
`PursuerAgent` runs the exported ONNX step graph (action μ, torch-free), building its
observation with sim/observation.py exactly as in training; `EvaderAgent` runs a sim
evader policy (heuristic or random) on a world view made from the tracks.

The pursuers of a team share one model, so they share one `PursuerBatch`: the first agent
to reach a control tick steps every pursuer in one batched ONNX call and the others take
their row. An agent running alone (`shark-runtime node agent`) steps the same batch, so its
commands are bit-identical to the one-process run's and to replay's.
"""

from __future__ import annotations

import threading
import types
from collections import OrderedDict
from pathlib import Path

import numpy as np

from sharkswarm.comms import schemas
from sharkswarm.models.onnx_policy import SHIPPED_PURSUER, OnnxPolicy
from sharkswarm.sim.evaders import make_evader
from sharkswarm.sim.motion import action_to_command
from sharkswarm.sim.observation import pursuer_observations
from sharkswarm.sim.world import WorldState

from .config import ConfigError, RuntimeConfig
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

    Results are kept for the last `keep` ticks, by camera stamp, so each agent takes its row
    of the tick it is at; the recurrent state restarts at an agent's first tick of an episode.
    """

    def __init__(self, team: Team, policy: OnnxPolicy, keep: int = 4):
        self.team, self.policy, self.keep = team, policy, keep
        self.state = policy.initial_state(team.n_pursuers)
        self.actions: OrderedDict[float, np.ndarray] = OrderedDict()  # stamp → μ (N, 2)
        self._lock = threading.Lock()

    def step(self, stamp: float, first_tick: bool, pos, vel, heading) -> np.ndarray | None:
        """μ (N, 2) of every pursuer at the tick `stamp`; None for a tick older than the kept ones."""
        with self._lock:
            if stamp in self.actions:
                return self.actions[stamp]
            if first_tick:
                self.state = self.policy.initial_state(self.team.n_pursuers)
            elif self.actions and stamp < next(reversed(self.actions)):
                return None
            obs = pursuer_observations(pos, vel, heading, self.team.n_pursuers, self.policy.layout)[0]
            mu, _, self.state = self.policy.step(obs, self.state)
            self.actions[stamp] = mu.astype(np.float64)
            while len(self.actions) > self.keep:
                self.actions.popitem(last=False)
            return self.actions[stamp]


class PursuerAgent(Agent):
    """A pursuer on the exported graph (observation in its card's layout, sim/observation.py; action μ): its row of the batch."""

    def __init__(self, team: Team, robot_id: int, batch: PursuerBatch):
        super().__init__(team, robot_id, batch.policy.card.dt)
        self.batch = batch
        self.slot = team.index(robot_id)

    def act(self, stamp, pos, vel, heading) -> np.ndarray | None:
        mu = self.batch.step(stamp, self.ticks.origin is None, pos, vel, heading)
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
        zeros = np.zeros(heading.shape)
        view = types.SimpleNamespace(config=self.team.world, batch_size=1,
                                     state=WorldState(pos=pos, heading=heading, speed=zeros, yaw_rate=zeros, vel=vel))
        return np.asarray(self.policy.act(view), dtype=np.float64)[0]


def make_agents(config: RuntimeConfig, policy: OnnxPolicy, team: Team) -> list[Agent]:
    """One agent per robot in world order: pursuers on one batch of `policy`, the evader on its configured policy."""
    batch = PursuerBatch(team, policy)
    agents: list[Agent] = [PursuerAgent(team, i, batch) for i in team.pursuer_ids]
    try:
        agents.append(EvaderAgent(team, config.evader_policy(), policy.card.dt))
    except (ValueError, FileNotFoundError) as err:
        raise ConfigError(f"policy.evader: {err}") from None
    return agents

"""PettingZoo ParallelEnv over one pool world (2 pursuers vs the heuristic evader by default).

Agents are "pursuer_0" … "pursuer_{N−1}"; observations are the flat float32 vectors of
sim/observation.py, actions a ∈ [−2, 2]² (tail-beat and offset, see sim/motion.py).
The evader is part of the environment. For training at scale use PoolWorld directly.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .evaders import make_evader
from .motion import ACTION_BOUND
from .observation import observation_dim
from .rng import draw_episode_seed
from .world import PoolWorld, WorldConfig


class PoolPursuitEnv(ParallelEnv):
    """N pursuers chase one evader in the pool; the episode ends on capture or at the horizon."""

    metadata = {"name": "sharkswarm_pool_pursuit_v0", "render_modes": []}

    def __init__(self, n_pursuers: int = 2, evader: str = "heuristic", config: WorldConfig | None = None):
        config = config or WorldConfig()
        if n_pursuers != config.n_pursuers:
            config = dataclasses.replace(config, n_pursuers=n_pursuers)
        self.config = config
        self.world = PoolWorld(config, batch_size=1, evader=make_evader(evader))
        self.possible_agents = [f"pursuer_{i}" for i in range(config.n_pursuers)]
        self.agents: list[str] = []
        dim = observation_dim(config.n_pursuers)
        self._obs_space = spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)
        self._act_space = spaces.Box(-ACTION_BOUND, ACTION_BOUND, shape=(2,), dtype=np.float32)
        self._seeder = np.random.default_rng()

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_space

    def _obs_dict(self, obs: np.ndarray) -> dict:
        return {a: obs[0, i].astype(np.float32) for i, a in enumerate(self.possible_agents)}

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._seeder = np.random.default_rng(seed)
        obs = self.world.reset([draw_episode_seed(self._seeder)])
        self.agents = list(self.possible_agents)
        return self._obs_dict(obs), {a: {} for a in self.agents}

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset()")
        missing = set(self.agents) - set(actions)
        if missing:
            raise ValueError(f"actions missing for {sorted(missing)}")
        joint = np.stack([np.asarray(actions[a], dtype=np.float64).reshape(-1) for a in self.possible_agents])
        result = self.world.step(joint[None])
        obs = self._obs_dict(result.obs)
        rewards = {a: float(result.reward[0, i]) for i, a in enumerate(self.possible_agents)}
        term = bool(result.terminated[0])
        trunc = bool(result.truncated[0])
        info = {"captured": bool(self.world.captured[0])}
        terminations = {a: term for a in self.agents}
        truncations = {a: trunc for a in self.agents}
        infos = {a: dict(info) for a in self.agents}
        if term or trunc:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

"""The pool world as a natively batched TorchRL environment: B worlds (sim/world.py) stepped in one call.

One group, "pursuer" (agents pursuer_0 … pursuer_{N−1}), with each agent's observation (the world's layout,
float32), action in [−α, α]² and reward; per environment done, terminated (a capture) and truncated (the
horizon). No global state: the centralised critics read every pursuer's observation, which holds every
robot's pose. An environment whose episode ends restarts by itself (TorchRL's partial "_reset") from its
next seed while the others go on (PoolWorld.reset_envs), and its episodes take the training evaders in
turn (sim/evaders.py EvaderTurns: environment b's k-th episode plays evaders[(b + k) % len(evaders)]).

Seeding: environment b draws its episodes' seeds from numpy's default_rng(seed + b), as sim/env.py's
PettingZoo env reset with seed + b draws them, so that its k-th episode is the one that env plays as its
k-th for the same evader.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from ..sim.evaders import EvaderTurns
from ..sim.motion import ACTION_BOUND
from ..sim.observation import observation_dim
from ..sim.rng import draw_episode_seed
from ..sim.world import PoolWorld, WorldConfig

GROUP = "pursuer"


class PoolEnv(EnvBase):
    """`num_envs` pool worlds of `config` as one TorchRL environment of batch size (num_envs,) (module
    docstring); `evaders`: the training evaders, taken in turn per episode."""

    def __init__(self, config: WorldConfig, evaders: list[str], num_envs: int, seed: int = 0, device="cpu"):
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"pool env: num_envs must be a positive integer, got {num_envs!r}")
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.config, self.turns = config, EvaderTurns(list(evaders))
        self.world = PoolWorld(config, num_envs, self.turns)
        n = config.n_pursuers
        self.group_map = {GROUP: [f"{GROUP}_{i}" for i in range(n)]}
        self.full_observation_spec_unbatched = Composite({GROUP: Composite(
            {"observation": Unbounded((n, observation_dim(n)), dtype=torch.float32, device=self.device)}, shape=(n,))})
        self.full_action_spec_unbatched = Composite({GROUP: Composite({"action": Bounded(
            -ACTION_BOUND, ACTION_BOUND, (n, 2), dtype=torch.float32, device=self.device)}, shape=(n,))})
        self.full_reward_spec_unbatched = Composite({GROUP: Composite(
            {"reward": Unbounded((n, 1), dtype=torch.float32, device=self.device)}, shape=(n,))})
        self.full_done_spec_unbatched = Composite(
            {k: Categorical(2, (1,), dtype=torch.bool, device=self.device) for k in ("done", "terminated", "truncated")})
        self._set_seed(seed)

    def _set_seed(self, seed: int | None) -> None:
        """Environment b's episode seeds from default_rng(seed + b); the next reset restarts every one."""
        seed = 0 if seed is None else int(seed)
        self._seeders = [np.random.default_rng(seed + b) for b in range(self.batch_size[0])]
        self.world.state = None

    def _seeds(self, rows: np.ndarray) -> np.ndarray:
        return np.array([draw_episode_seed(self._seeders[b]) for b in rows], dtype=np.uint64)

    def _output(self, obs: np.ndarray, terminated: np.ndarray, truncated: np.ndarray,
                reward: np.ndarray | None = None) -> TensorDict:
        b, n = obs.shape[:2]
        group = {"observation": torch.as_tensor(obs, dtype=torch.float32)}
        if reward is not None:
            group["reward"] = torch.as_tensor(reward, dtype=torch.float32).unsqueeze(-1)
        terminated = torch.as_tensor(terminated).reshape(b, 1)
        truncated = torch.as_tensor(truncated).reshape(b, 1)
        return TensorDict({GROUP: TensorDict(group, batch_size=(b, n)), "done": terminated | truncated,
                           "terminated": terminated, "truncated": truncated}, batch_size=(b,), device=self.device)

    def _reset(self, tensordict: TensorDict | None = None, **kwargs) -> TensorDict:
        b = self.batch_size[0]
        mask = tensordict.get("_reset", None) if tensordict is not None else None
        mask = np.ones(b, dtype=bool) if mask is None else mask.reshape(b).cpu().numpy()
        if self.world.state is None:  # the first episodes (after construction or set_seed): every environment
            obs = self.world.reset(self._seeds(np.arange(b)))
        else:
            obs = self.world.reset_envs(mask, self._seeds(np.flatnonzero(mask)))
        none = np.zeros(b, dtype=bool)
        return self._output(obs, none, none)

    def _step(self, tensordict: TensorDict) -> TensorDict:
        actions = tensordict.get((GROUP, "action")).detach().cpu().numpy().astype(np.float64)
        result = self.world.step(actions)
        return self._output(result.obs, result.terminated, result.truncated, result.reward)

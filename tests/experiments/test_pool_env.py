"""The batched TorchRL pool env: BenchMARL's specs, and its episodes, restarting one environment at a time,
equal to the PettingZoo env's (sim/env.py, what the baselines stepped one environment at a time before)."""

import dataclasses

import numpy as np
import pytest
import torch

pytest.importorskip("benchmarl", reason="needs the experiments extra")

from torchrl.envs.utils import check_env_specs  # noqa: E402

from sharkswarm.experiments import baselines  # noqa: E402
from sharkswarm.experiments.pool_env import PoolEnv  # noqa: E402
from sharkswarm.models import magrpo  # noqa: E402
from sharkswarm.sim.env import PoolPursuitEnv  # noqa: E402
from sharkswarm.sim.evaders import make_evader  # noqa: E402
from sharkswarm.sim.pursuers import PurePursuit  # noqa: E402

torch.set_num_threads(1)
# the M²GRPO recipe's world (the baselines' world), on a shorter horizon
RECIPE = magrpo.make_config("scratch")
WORLD = dataclasses.replace(magrpo.world_config(RECIPE), horizon=20)
EVADERS = ["heuristic", "random", "learned"]


def test_the_pool_task_is_a_batched_env_with_benchmarl_specs():
    task = baselines.PoolTask("POOL", {"world": WORLD.to_dict(), "evaders": EVADERS})
    env = task.get_env_fun(4, True, 0, "cpu")()
    assert env.batch_size == (4,) and task.group_map(env) == {"pursuer": ["pursuer_0", "pursuer_1"]}
    assert task.observation_spec(env)["pursuer", "observation"].shape == (2, 19)  # per environment
    action = task.action_spec(env)["pursuer", "action"]
    assert action.shape == (2, 2) and float(action.space.low.min()) == -2.0 and float(action.space.high.max()) == 2.0
    assert task.max_steps(env) == 20 and task.state_spec(env) is None and task.info_spec(env) is None
    check_env_specs(env, seed=0)
    with pytest.raises(ValueError, match="num_envs"):
        PoolEnv(WORLD, EVADERS, 0)


def chase(env: PoolEnv, noise: np.random.Generator) -> np.ndarray:
    """Pure pursuit with some noise, float32 as a policy gives it: captures end episodes at different steps."""
    actions = PurePursuit().act(env.world.observe("world-v1")) + noise.normal(0.0, 0.5, (env.batch_size[0], 2, 2))
    return np.clip(actions, -2.0, 2.0).astype(np.float32)


def test_each_environment_plays_the_pettingzoo_envs_episodes_restarting_alone():
    """Environment b of the batch, seed S: the episodes of sim/env.py's env reset with seed S + b (then
    reset for each next episode), its k-th played by EVADERS[(b + k) % 3], under the same actions."""
    n_envs, seed, steps = 4, 7, 70
    env = PoolEnv(WORLD, EVADERS, n_envs, seed=seed)
    noise = np.random.default_rng(0)
    td = env.reset()
    first = td["pursuer", "observation"].clone()
    records = []
    for _ in range(steps):
        actions = chase(env, noise)
        td.set(("pursuer", "action"), torch.as_tensor(actions))
        out, td = env.step_and_maybe_reset(td)
        records.append((actions, out["next"], td["pursuer", "observation"].clone()))
    done = torch.stack([r["done"][:, 0] for _, r, _ in records])
    assert (done.any(1) & ~done.all(1)).any(), "no environment restarted while the others went on"
    for b in range(n_envs):
        reference, k = PoolPursuitEnv(2, EVADERS[b % 3], WORLD), 0
        obs, _ = reference.reset(seed=seed + b)
        np.testing.assert_array_equal(first[b].numpy(), np.stack([obs[a] for a in reference.possible_agents]))
        for actions, result, restarted in records:
            obs, rewards, terms, truncs, _ = reference.step({a: actions[b, i] for i, a in enumerate(reference.possible_agents)})
            np.testing.assert_array_equal(result["pursuer", "observation"][b].numpy(),
                                          np.stack([obs[a] for a in reference.possible_agents]))
            np.testing.assert_array_equal(result["pursuer", "reward"][b, :, 0].numpy(),
                                          np.array([rewards[a] for a in reference.possible_agents], dtype=np.float32))
            assert bool(result["terminated"][b]) == terms["pursuer_0"]
            assert bool(result["truncated"][b]) == truncs["pursuer_0"]
            if terms["pursuer_0"] or truncs["pursuer_0"]:
                k += 1
                reference.world.evader = make_evader(EVADERS[(b + k) % 3])
                obs, _ = reference.reset()
                np.testing.assert_array_equal(restarted[b].numpy(), np.stack([obs[a] for a in reference.possible_agents]))
        assert k >= 3  # every environment played several episodes

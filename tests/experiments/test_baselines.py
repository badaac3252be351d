"""The BenchMARL baselines: the pool task TorchRL sees, resuming from a checkpoint, the exported pursuer."""

import glob

import numpy as np
import pytest
import torch

pytest.importorskip("benchmarl", reason="needs the experiments extra")

from sharkswarm.experiments import baselines  # noqa: E402
from sharkswarm.sim.world import WorldConfig  # noqa: E402

torch.set_num_threads(1)
WORLD = WorldConfig(n_pursuers=2, horizon=20, observation="ego-v2")


def test_the_pool_task_is_the_project_env_through_torchrl():
    task = baselines.PoolTask("POOL", {"world": WORLD.to_dict(), "evaders": ["heuristic", "random"]})
    env = task.get_env_fun(1, True, 0, "cpu")()
    assert task.group_map(env) == {"pursuer": ["pursuer_0", "pursuer_1"]}
    assert task.observation_spec(env)["pursuer", "observation"].shape == (2, 19)
    action = task.action_spec(env)["pursuer", "action"]
    assert action.shape == (2, 2) and float(action.space.low.min()) == -2.0 and float(action.space.high.max()) == 2.0
    assert task.max_steps(env) == 20 and task.state_spec(env) is None
    rollout = env.rollout(45, break_when_any_done=False)
    assert rollout["next", "done"].sum() >= 2  # episodes end at the horizon (or a capture) and restart
    raw = baselines.RotatingEvaderEnv(WORLD, ["heuristic", "random"])
    names = []
    for _ in range(3):
        raw.reset(seed=1)
        names.append(raw.world.evader.name)
    assert names == ["heuristic", "random", "heuristic"]


def test_a_baseline_resumes_from_its_checkpoint_with_its_costs_and_value_norm(tmp_path):
    first = baselines.train("mappo", WORLD, ["heuristic", "random"], 40, 1, tmp_path, quick=True)
    assert first["env_steps"] == 40  # one batch: 2 environments × 20 steps
    second = baselines.train("mappo", WORLD, ["heuristic", "random"], 80, 1, tmp_path, quick=True)
    assert second["env_steps"] == 80 and second["cpu_s"] > first["cpu_s"]  # continued, costs carried over
    (checkpoint,) = glob.glob(str(tmp_path / "benchmarl" / "*" / "checkpoints" / "checkpoint_80.pt"))
    norm = torch.load(checkpoint, weights_only=False)["sharkswarm_value_norms"]["pursuer"]
    assert float(norm["debias"]) > 0
    pursuer = baselines.BenchmarlPursuer(tmp_path / "policy.pt")
    actions = pursuer.act(np.zeros((3, 2, 19)))
    assert actions.shape == (3, 2, 2) and np.abs(actions).max() <= 2.0
    assert np.array_equal(actions, pursuer.act(np.zeros((3, 2, 19))))  # deterministic
    with pytest.raises(ValueError, match="2 pursuers"):
        pursuer.act(np.zeros((3, 3, 23)))


def test_unknown_baseline_is_named():
    with pytest.raises(ValueError, match="unknown baseline 'qmix'"):
        baselines.algorithm_setup("qmix", 100, 20, True)

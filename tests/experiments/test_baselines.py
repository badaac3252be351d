"""The BenchMARL baselines: resuming from a checkpoint, the learning curve, the exported pursuer."""

import csv
import glob

import numpy as np
import pytest
import torch

pytest.importorskip("benchmarl", reason="needs the experiments extra")

from sharkswarm.experiments import baselines  # noqa: E402
from sharkswarm.sim.world import WorldConfig  # noqa: E402

torch.set_num_threads(1)
WORLD = WorldConfig(n_pursuers=2, horizon=20, observation="ego-v2")


def test_a_baseline_resumes_from_its_checkpoint_with_its_costs_and_value_norm(tmp_path):
    first = baselines.train("mappo", WORLD, ["heuristic", "random"], 40, 1, tmp_path, quick=True)
    assert first["env_steps"] == 40  # one batch: 2 environments × 20 steps
    second = baselines.train("mappo", WORLD, ["heuristic", "random"], 80, 1, tmp_path, quick=True)
    assert second["env_steps"] == 80 and second["cpu_s"] > first["cpu_s"]  # continued, costs carried over
    (checkpoint,) = glob.glob(str(tmp_path / "benchmarl" / "*" / "checkpoints" / "checkpoint_80.pt"))
    norm = torch.load(checkpoint, weights_only=False)["sharkswarm_value_norms"]["pursuer"]
    assert float(norm["debias"]) > 0
    curve = list(csv.DictReader((tmp_path / "log.csv").open()))
    assert [int(r["env_steps"]) for r in curve] == [40, 80]  # the resumed run's curve continues the first's
    assert all(int(r["episodes"]) == 2 and int(r["captures"]) <= 2 for r in curve)  # 2 environments × 1 episode
    pursuer = baselines.BenchmarlPursuer(tmp_path / "policy.pt")
    actions = pursuer.act(np.zeros((3, 2, 19)))
    assert actions.shape == (3, 2, 2) and np.abs(actions).max() <= 2.0
    assert np.array_equal(actions, pursuer.act(np.zeros((3, 2, 19))))  # deterministic
    with pytest.raises(ValueError, match="2 pursuers"):
        pursuer.act(np.zeros((3, 3, 23)))


def test_unknown_baseline_is_named():
    with pytest.raises(ValueError, match="unknown baseline 'qmix'"):
        baselines.algorithm_setup("qmix", 100, 20, True)

"""benchmarks/trainer_equivalence.py: how two trainers' outputs on the same inputs are compared."""

import pytest
import torch

from trainer_equivalence import compare  # benchmarks/trainer_equivalence.py


def result(actions, mask, weight):
    starts = torch.zeros(3, 2, 19)
    return dict(rollouts={7: dict(starts=starts, actions=actions, mask=mask)},
                before={"w": torch.zeros(4), "steps": torch.tensor(3)}, after={"w": weight, "steps": torch.tensor(4)})


def test_actions_count_until_the_first_environment_ends_and_weights_by_their_largest_gap():
    actions = torch.zeros(3, 2, 10, 2)
    mask = torch.ones(3, 10)
    mask[1, 6:] = 0  # environment 1 ends after 6 steps
    theirs = actions.clone()
    theirs[0, 0, 3] = 1e-5  # before the end: counted
    theirs[2, 1, 8] = 2.0  # after it: the trajectories have parted, not counted
    figures = compare(result(actions, mask, torch.tensor([0.0, 1e-3, 0.0, 0.0])),
                      result(theirs, mask, torch.tensor([0.0, 1e-3 + 1e-12, 0.0, 0.0])))
    assert figures["rollouts"][7] == dict(starts_equal=True, steps=6, action_gap=pytest.approx(1e-5))
    assert figures["weight_gap"] == pytest.approx(1e-12, rel=1e-3) and figures["weight_change"] == pytest.approx(1e-3)

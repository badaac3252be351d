"""Check: the MAGRPO trainer of this working tree computes what a git revision's trainer computes.

Both versions are imported side by side (each from its own tree through train_throughput.py's
folder of links, each in a process of its own) and given the same inputs, from a trained policy
(`--policy`, the working tree's file):

    rollout   `collect` of the `scratch` preset at the given updates, the same torch seed: the
              initial states (hard-start screening included) must be equal, and the sampled
              actions equal to float32 rounding until the first environment finishes — from there
              the versions draw the exploration noise for different sets of environments (the
              faster trainer steps only those still playing), so the trajectories part
    PPO       `ppo_update` in float64 on one batch (the working tree's rollout), the same weights
              and minibatch draw: the weights after it must be equal to float64 rounding

docs/results.md ("The same recipe on the faster trainer") gives the figures.

    python benchmarks/trainer_equivalence.py --baseline 9e4e251 [--updates 600 601 602]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import torch

from train_throughput import ROOT, package_shim, revision_tree

# the child: one version's rollouts (and, given a batch file, its PPO update on that batch)
CHILD = r"""
import sys, torch
from sharkswarm.models import magrpo
from sharkswarm.models.policy import load_policy
torch.set_num_threads(1)
policy, out, batch_file, *updates = sys.argv[1:]
cfg = magrpo.make_config("scratch")
team = load_policy(policy)
result = dict(rollouts={})
for u in map(int, updates):
    torch.manual_seed(u)
    batch, returns, _, _ = magrpo.collect(team, cfg, u, cfg.noise_end)
    result["rollouts"][u] = dict(starts=batch["obs"][:, :, 0], actions=batch["actions"], mask=batch["mask"][:, 0])
    if u == int(updates[0]):
        adv = magrpo.group_advantages(returns, cfg)[0]
        result["batch"] = dict(batch={k: v.double() for k, v in batch.items()},
                               adv=torch.as_tensor(adv.reshape(-1, *adv.shape[2:]), dtype=torch.float64))
given = torch.load(batch_file, weights_only=False) if batch_file != "-" else result["batch"]
team = team.double().train()
before = {k: v.clone() for k, v in team.state_dict().items()}
torch.manual_seed(0)  # the same minibatches
magrpo.ppo_update(team, torch.optim.Adam(team.parameters(), lr=cfg.lr), given["batch"], given["adv"], cfg,
                  cfg.noise_end)
result.update(before=before, after=team.state_dict())
torch.save(result, out)
"""


def run(shim: Path, out: Path, policy: Path, batch: str, updates: list[int]) -> dict:
    subprocess.run([sys.executable, "-c", CHILD, str(policy), str(out), batch, *map(str, updates)],
                   env=dict(os.environ, PYTHONPATH=str(shim)), cwd=out.parent, check=True)
    return torch.load(out, weights_only=False)


def compare(current: dict, baseline: dict) -> dict:
    """Per update: initial states equal, steps before an environment ends, the largest action gap over
    them; of the PPO update: the largest weight gap and the largest weight change."""
    figures = dict(rollouts={})
    for u, mine in current["rollouts"].items():
        theirs = baseline["rollouts"][u]
        playing = (mine["mask"] > 0).all(0) & (theirs["mask"] > 0).all(0)  # steps before any environment ended
        steps = int(playing.long().cumprod(0).sum())
        gap = (mine["actions"][:, :, :steps] - theirs["actions"][:, :, :steps]).abs().max().item() if steps else 0.0
        figures["rollouts"][u] = dict(starts_equal=torch.equal(mine["starts"], theirs["starts"]), steps=steps,
                                      action_gap=gap)
    floats = [k for k, v in current["after"].items() if v.is_floating_point()]
    figures["weight_gap"] = max((current["after"][k] - baseline["after"][k]).abs().max().item() for k in floats)
    figures["weight_change"] = max((current["after"][k] - current["before"][k]).abs().max().item() for k in floats)
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, help="git revision to compare with")
    parser.add_argument("--policy", default=str(ROOT / "models/policies/m2grpo_scratch.pt"))
    parser.add_argument("--updates", type=int, nargs="+", default=[600, 601, 602])
    args = parser.parse_args()
    policy = Path(args.policy).resolve()
    with tempfile.TemporaryDirectory(prefix="trainer-equivalence-") as tmp:
        tmp = Path(tmp)
        with revision_tree(args.baseline, tmp / "baseline") as base_tree:
            current = run(package_shim(ROOT, tmp / "shim-current"), tmp / "current.pt", policy, "-", args.updates)
            torch.save(current["batch"], tmp / "batch.pt")
            baseline = run(package_shim(base_tree, tmp / "shim-baseline"), tmp / "baseline.pt", policy,
                           str(tmp / "batch.pt"), args.updates)
    figures = compare(current, baseline)
    for u, r in figures["rollouts"].items():
        print(f"update {u}: initial states equal {r['starts_equal']}; actions of the first {r['steps']} steps "
              f"(before an environment ends) differ by at most {r['action_gap']:.1e}")
    print(f"PPO update in float64 on one batch: weights differ by at most {figures['weight_gap']:.1e} (the update "
          f"moved them by up to {figures['weight_change']:.1e})")


if __name__ == "__main__":
    main()

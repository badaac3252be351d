"""Benchmark: where one MAGRPO update's CPU time goes (docs/benchmarks.md, "Training throughput").

Plays `--updates` updates of a preset (after one warm-up update) under cProfile, on one torch
thread, from a fresh policy (`--policy` starts from a trained one instead, as most of a run's
updates are: its episodes end in captures, which the rollout and the PPO epochs skip), and prints
each phase's share of the CPU time — the rollout (the hard-start screening, the policy's steps, the
pool world with its evaders) and the PPO epochs (forward, backward, optimiser) — then the
functions with the most cumulative time. The same updates timed without the profiler first give the
phases' CPU seconds as they run (cProfile's cost per Python call inflates the Python-heavy world).

    python benchmarks/profile_update.py [--preset scratch] [--updates 3] [--policy models/policies/m2grpo_scratch.pt]
"""

from __future__ import annotations

import argparse
import copy
import cProfile
import pstats
import time

import torch

from sharkswarm.models import magrpo
from sharkswarm.models.policy import TeamPolicy, load_policy

# phase → (file suffix, function name) whose cumulative time it is
PHASES = {
    "rollout": ("models/magrpo.py", "collect"),
    "  hard-start screening": ("models/magrpo.py", "hard_starts"),
    "  policy steps": ("models/policy.py", "step"),
    "  pool world and evaders": ("sim/world.py", "step"),
    "PPO epochs": ("models/magrpo.py", "ppo_update"),
    "  forward": ("models/policy.py", "forward"),
    "  backward": ("torch/_tensor.py", "backward"),
    "  optimiser": ("torch/optim/adam.py", "step"),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="scratch")
    parser.add_argument("--updates", type=int, default=3)
    parser.add_argument("--policy", help="start from this trained policy file (same architecture)")
    parser.add_argument("--top", type=int, default=25, help="functions listed by cumulative time")
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg = magrpo.make_config(args.preset)
    torch.manual_seed(cfg.seed)
    team = TeamPolicy(cfg.policy, cfg.shared, cfg.n_pursuers)
    if args.policy:
        team.load_state_dict(load_policy(args.policy).state_dict())
    optimizer = torch.optim.Adam(team.parameters(), lr=cfg.lr, foreach=True)
    first = cfg.updates // 2 if args.policy else 0  # a trained policy: mid-run noise and evaders

    spent = dict(screening=0.0, rollout=0.0, ppo=0.0)  # process time of each phase, without the profiler
    hard_starts = magrpo.hard_starts

    def screening(*args, **kwargs):
        start = time.process_time()
        try:
            return hard_starts(*args, **kwargs)
        finally:
            spent["screening"] += time.process_time() - start

    def update(u: int) -> None:
        noise = cfg.noise_start + u / max(cfg.updates - 1, 1) * (cfg.noise_end - cfg.noise_start)
        team.eval()
        start = time.process_time()
        batch, returns, _, _ = magrpo.collect(team, cfg, u, noise)
        spent["rollout"] += time.process_time() - start
        advantages = magrpo.group_advantages(returns, cfg)[0]
        team.train()
        start = time.process_time()
        magrpo.ppo_update(team, optimizer, batch, torch.as_tensor(
            advantages.reshape(-1, *advantages.shape[2:]), dtype=torch.float32), cfg, noise)
        spent["ppo"] += time.process_time() - start

    # the same updates twice from the same weights: timed as they run, then under the profiler
    update(first)
    start_weights, start_optimizer = copy.deepcopy(team.state_dict()), copy.deepcopy(optimizer.state_dict())
    magrpo.hard_starts = screening
    spent.update(screening=0.0, rollout=0.0, ppo=0.0)
    for u in range(first + 1, first + 1 + args.updates):
        update(u)
    magrpo.hard_starts = hard_starts
    team.load_state_dict(start_weights)
    optimizer.load_state_dict(start_optimizer)
    print(f"without the profiler, CPU s an update: hard-start screening {spent['screening'] / args.updates:.2f}, "
          f"the rest of the rollout {(spent['rollout'] - spent['screening']) / args.updates:.2f}, "
          f"PPO epochs {spent['ppo'] / args.updates:.2f}")
    profile = cProfile.Profile(timer=time.process_time)
    profile.enable()
    for u in range(first + 1, first + 1 + args.updates):
        update(u)
    profile.disable()
    stats = pstats.Stats(profile)
    total = stats.total_tt
    cumulative = [((file, name), entry[3]) for (file, _, name), entry in stats.stats.items()]
    print(f"preset {args.preset}, {args.updates} updates from {args.policy or 'a fresh policy'}: "
          f"{total / args.updates:.2f} CPU s an update under the profiler")
    for phase, (suffix, name) in PHASES.items():
        # the outermost of same-named functions in that file (TeamPolicy.step calls MambaPolicy.step)
        spent = max((t for (file, fn), t in cumulative if fn == name and file.endswith(suffix)), default=0.0)
        print(f"{phase:<28}{100 * spent / total:5.1f} %")
    print()
    stats.sort_stats("cumulative").print_stats(args.top)


if __name__ == "__main__":
    main()

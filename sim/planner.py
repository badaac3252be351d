"""A privileged look-ahead planner for the pursuer team: a teacher and a reference, not a robot controller.

It sees what no pursuer has at run time — the world's true state and the evader's policy —
and plans by simulation. Every control step, for each environment:

  1. enumerate joint options: each pursuer either swims a fixed heading (one of
     `n_headings` compass directions, full speed, via the shared steering law) or follows
     `Intercept` (sim/pursuers.py); all combinations when there are at most
     `max_candidates`, otherwise a seeded sample that always holds all-intercept;
  2. copy the environment once per option and simulate `lookahead` steps with the world's
     own dynamics and a model of the evader (the same evader policy): the option for the
     first `hold` steps, then everybody on `Intercept`;
     with a `continuation` policy (a learned pursuer), that policy takes Intercept's place,
     both as the "keep going" option and after `hold`: the plan is then one step of policy
     improvement by rollout over that policy (Bertsekas' rollout algorithm);
  3. score each copy: a capture scores 100 − its capture time in s (earlier is better);
     otherwise −(nearest pursuer's gap + ¼ × the sum of the gaps) in m at the end; minus
     `deviation_cost` for every pursuer on a fixed heading, so the plan stays on Intercept
     unless leaving it clearly pays (a teacher that flips between near-equal headings is
     hard to imitate; docs/results.md compares the costs);
  4. return the best option's first action.

It is what the learner's warm start imitates (`bc_teacher = "planner"`, models/magrpo.py)
and the upper reference of the evaluation tables; it cannot run in the pool, so it is not
one of the non-learning baselines a learned policy is compared with.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from .evaders import make_evader
from .pursuers import Intercept
from .steering import steer
from .world import PoolWorld, WorldConfig

CAPTURE_SCORE = 100.0  # ≫ any gap in the pool, so every capture outranks every miss


class LookaheadPlanner:
    """Plans the whole team's actions by simulating joint options in copies of the world."""

    name = "planner"

    def __init__(self, config: WorldConfig, evader: str, n_headings: int = 8, hold: int = 2,
                 lookahead: int = 16, max_candidates: int = 128, deviation_cost: float = 1.0, seed: int = 0):
        if not 1 <= hold <= lookahead:
            raise ValueError(f"planner: need 1 <= hold <= lookahead, got hold={hold}, lookahead={lookahead}")
        if n_headings < 1 or max_candidates < 1:
            raise ValueError(f"planner: n_headings and max_candidates must be >= 1, got {n_headings}, {max_candidates}")
        self.config = config
        # The copies simulate the true state: no process noise, no tracker between them and the options.
        self.model_config = dataclasses.replace(config, horizon=lookahead, process_noise=False, tracker=None)
        self.evader = evader
        make_evader(evader)  # fail now on an unknown name
        self.hold, self.lookahead, self.deviation_cost = hold, lookahead, deviation_cost
        self.headings = np.linspace(-np.pi, np.pi, n_headings, endpoint=False)
        n_options, n = n_headings + 1, config.n_pursuers  # option n_headings = follow the continuation
        if n_options**n <= max_candidates:
            options = np.array(list(itertools.product(range(n_options), repeat=n)))
        else:
            sample = np.random.default_rng(seed).integers(0, n_options, size=(max_candidates - 1, n))
            options = np.concatenate([np.full((1, n), n_headings), sample])
        self.options = options  # (C, N) option index per pursuer
        self.deviations = (options < n_headings).sum(axis=1)  # (C,) pursuers on a fixed heading
        self.intercept = Intercept(pursuer_speed=config.pursuer_profile.max_speed)

    def plan(self, world: PoolWorld, continuation=None) -> np.ndarray:
        """Actions (B, N, 2) for every environment of `world` (zeros for those already finished).

        continuation: None (Intercept) or a team policy with `act(obs)` and `fork(envs)` (a copy
        of its state for the environments `envs`, repeats allowed), in its state before this
        step's observation; the planner forks it and leaves it as it was.
        """
        n, c = self.config.n_pursuers, len(self.options)
        actions = np.zeros((world.batch_size, n, 2))
        active = np.flatnonzero(~world.done)
        if active.size == 0:
            return actions
        copies = PoolWorld(self.model_config, active.size * c, make_evader(self.evader))
        obs = copies.reset(np.arange(active.size * c), state=world.state.take(np.repeat(active, c)))
        follow = self.intercept if continuation is None else continuation.fork(np.repeat(active, c))
        option = np.tile(self.options, (active.size, 1))  # (A·C, N)
        first = None
        for t in range(self.lookahead):
            a = follow.act(copies.observe_for(follow, obs))
            if t < self.hold:
                fixed = option < len(self.headings)
                heading = copies.state.heading[:, :n]
                target = self.headings[np.minimum(option, len(self.headings) - 1)]
                a = np.where(fixed[..., None], steer(heading, target), a)
            if first is None:
                first = a
            obs = copies.step(a).obs
            if copies.done.all():
                break
        s = copies.state
        gap = np.linalg.norm(s.pos[:, :n] - s.pos[:, n:n + 1], axis=-1)
        score = np.where(copies.captured, CAPTURE_SCORE - np.nan_to_num(copies.capture_time),
                         -(gap.min(axis=-1) + 0.25 * gap.sum(axis=-1)))
        score -= self.deviation_cost * np.tile(self.deviations, active.size)
        best = score.reshape(active.size, c).argmax(axis=1)
        actions[active] = first.reshape(active.size, c, n, 2)[np.arange(active.size), best]
        return actions


class RolloutPlanner:
    """The planner with a pursuer policy as its continuation (`planner:FILE` in shark-policy eval).

    The policy's state follows the real episode (it sees every observation, as if it were
    driving); each step the planner forks it into the copies of the world. What this reaches
    is what one step of policy improvement over that policy can reach; privileged like the
    planner, so a reference and a teacher (`bc_teacher = "rollout"`), not a pool controller.
    """

    def __init__(self, planner: LookaheadPlanner, policy):
        self.planner, self.policy = planner, policy
        self.name = f"{planner.name}:{getattr(policy, 'name', 'policy')}"

    def reset(self, batch_size: int) -> None:
        self.policy.reset(batch_size)

    def plan(self, world: PoolWorld, obs: np.ndarray) -> np.ndarray:
        actions = self.planner.plan(world, continuation=self.policy)
        self.policy.act(obs)  # advance its state on the observation the real pursuers got
        return actions

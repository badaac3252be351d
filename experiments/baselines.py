"""MAPPO, MASAC and MHPPO through BenchMARL on the pool world as a batched TorchRL env (experiments/pool_env.py).

The pool world, its observations, action bounds [−α, α]², horizon, rewards and training evaders are the
M²GRPO cell's (the world config of the shipped recipe, the evaders taken in turn per episode); the
paper's hyperparameters are mapped onto BenchMARL's fields in `algorithm_setup` (docs/experiments.md
gives the table). MAPPO's value normalisation, which BenchMARL lacks, is added by `ValueNormMappo`.
A trained policy is exported as `BenchmarlPursuer` (the pursuer interface of sim/pursuers.py), which the
project's evaluator (models/evaluate.py) runs like any other pursuer.
"""

from __future__ import annotations

import csv
import glob
import time
from pathlib import Path

import numpy as np
import torch
from benchmarl.algorithms import MappoConfig, MasacConfig
from benchmarl.algorithms.mappo import Mappo
from benchmarl.environments.common import TaskClass
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.experiment.callback import Callback
from benchmarl.models.mlp import MlpConfig
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ..sim.world import WorldConfig
from .happo import ValueNorm
from .pool_env import GROUP, PoolEnv

POLICY_FORMAT = "sharkswarm-benchmarl"


class PoolTask(TaskClass):
    """The pool pursuit as a BenchMARL task: config = {"world": WorldConfig dict, "evaders": [names]}; its
    env is natively batched (num_envs pool worlds in one PoolEnv), so BenchMARL steps it as it is."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None, device):
        world, evaders = WorldConfig.from_dict(self.config["world"]), list(self.config["evaders"])
        return lambda: PoolEnv(world, evaders, num_envs, seed=seed, device=device)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env) -> bool:
        return False

    def max_steps(self, env) -> int:
        return int(self.config["world"]["horizon"])

    def group_map(self, env) -> dict[str, list[str]]:
        return env.group_map

    def observation_spec(self, env):
        return env.full_observation_spec_unbatched.clone()

    def action_spec(self, env):
        return env.full_action_spec_unbatched.clone()

    def info_spec(self, env):
        return None

    def state_spec(self, env):
        return None  # the centralised critics read every pursuer's observation

    def action_mask_spec(self, env):
        return None

    @staticmethod
    def env_name() -> str:
        return "sharkswarm"


class ValueNormMappo(Mappo):
    """BenchMARL's MAPPO with MAPPO's value normalisation: the critic's output is denormalised by running
    statistics of the value targets (updated every batch), and the critic loss is taken on the normalised
    scale (divided by the targets' variance), as if the critic predicted normalised values."""

    def __init__(self, **kwargs):
        self.value_norms = {}
        super().__init__(**kwargs)

    def get_critic(self, group: str) -> TensorDictModule:
        norm = self.value_norms.setdefault(group, ValueNorm())
        denormalise = TensorDictModule(_Denormalise(norm), in_keys=[(group, "state_value")],
                                       out_keys=[(group, "state_value")])
        return TensorDictSequential(super().get_critic(group), denormalise)

    def process_batch(self, group: str, batch):
        batch = super().process_batch(group, batch)
        self.value_norms[group].update(batch.get((group, "value_target")))
        return batch

    def process_loss_vals(self, group: str, loss_vals):
        loss_vals = super().process_loss_vals(group, loss_vals)
        _, std = self.value_norms[group].stats()
        loss_vals.set("loss_critic", loss_vals["loss_critic"] / float(std) ** 2)
        return loss_vals


class _Denormalise:
    """v = μ + σ v̂ with the running statistics of a ValueNorm (kept outside the critic's parameters)."""

    def __init__(self, norm: ValueNorm):
        self.norm = norm

    def __call__(self, value: torch.Tensor) -> torch.Tensor:
        return self.norm.denormalize(value)


class ValueNormMappoConfig(MappoConfig):
    @staticmethod
    def associated_class():
        return ValueNormMappo


class CostMeter(Callback):
    """Training CPU and wall time, split into collection and learning, carried across checkpoints; and the
    value normalisation's statistics, which BenchMARL's checkpoint does not hold."""

    def __init__(self):
        super().__init__()
        self.totals = dict(cpu_s=0.0, wall_s=0.0, collection_cpu_s=0.0, learning_cpu_s=0.0)
        self._mark = None

    def __getstate__(self):  # BenchMARL pickles its callbacks with the config, without the experiment
        return {"totals": dict(self.totals), "_mark": None, "experiment": None}

    def _tick(self, key: str | None) -> None:
        now = (time.process_time(), time.perf_counter())
        if self._mark is not None and key is not None:
            cpu, wall = now[0] - self._mark[0], now[1] - self._mark[1]
            self.totals[key] += cpu
            self.totals["cpu_s"] += cpu
            self.totals["wall_s"] += wall
        self._mark = now

    def on_setup(self):
        self._tick(None)

    def on_batch_collected(self, batch):
        self._tick("collection_cpu_s")

    def on_train_end(self, training_td, group: str):
        self._tick("learning_cpu_s")

    def on_state_dict(self, state_dict):
        state_dict["sharkswarm_cost"] = dict(self.totals)
        norms = getattr(self.experiment.algorithm, "value_norms", {})
        state_dict["sharkswarm_value_norms"] = {g: n.state_dict() for g, n in norms.items()}

    def on_load_state_dict(self, state_dict):
        self.totals = dict(state_dict.get("sharkswarm_cost", self.totals))
        for group, norm in getattr(self.experiment.algorithm, "value_norms", {}).items():
            if group in state_dict.get("sharkswarm_value_norms", {}):
                norm.load_state_dict(state_dict["sharkswarm_value_norms"][group])


class LearningCurve(Callback):
    """One row per collected batch into `path` (CSV): the env steps so far, the episodes that ended in the
    batch, their captures and mean return (per pursuer, BenchMARL's collection return); the rows travel
    in BenchMARL's checkpoint, so that a resumed run's curve continues its own."""

    FIELDS = ("env_steps", "episodes", "captures", "episode_return")

    def __init__(self, path: str | Path):
        super().__init__()
        self.path, self.rows = Path(path), []

    def __getstate__(self):
        return {"path": self.path, "rows": list(self.rows), "experiment": None}

    def on_batch_collected(self, batch):
        done, terminated = batch.get(("next", "done")), batch.get(("next", "terminated"))
        self.rows.append(dict(env_steps=int(self.experiment.total_frames), episodes=int(done.sum()),
                              captures=int((terminated & done).sum()), episode_return=float(self.experiment.mean_return)))
        with self.path.open("w", newline="") as f:
            writer = csv.DictWriter(f, self.FIELDS)
            writer.writeheader()
            writer.writerows(self.rows)

    def on_state_dict(self, state_dict):
        state_dict["sharkswarm_curve"] = list(self.rows)

    def on_load_state_dict(self, state_dict):
        self.rows = list(state_dict.get("sharkswarm_curve", []))


# ---- the paper's hyperparameters on BenchMARL's fields ------------------------------------------------
METHODS = ("mappo", "mhppo", "masac")


def algorithm_setup(method: str, budget: int, horizon: int, quick: bool):
    """(algorithm config, ExperimentConfig changes) of a method for an env-step budget (docs/experiments.md).

    On-policy: one batch = 80 episodes of the horizon (M²GRPO's update: 8 groups × 10 environments),
    K = 20 epochs of the whole batch (one minibatch); off-policy: BenchMARL's default ratio of 1000
    gradient steps per 6000 frames on that batch size, batch 256 from a 10⁶-frame replay buffer.
    """
    if method not in METHODS:
        raise ValueError(f"unknown baseline {method!r}; choose from {list(METHODS)}")
    envs = 2 if quick else 10
    frames = envs * horizon * (1 if quick else 8)
    common = dict(lr=1e-3, gamma=0.99, max_n_frames=max(frames, budget // frames * frames),
                  share_policy_params=method != "mhppo")
    if method in ("mappo", "mhppo"):
        algo = ValueNormMappoConfig(share_param_critic=method == "mappo", clip_epsilon=0.2, entropy_coef=0.0,
                                    critic_coef=1.0, loss_critic_type="l2", lmbda=0.95,
                                    scale_mapping="biased_softplus_1.0", use_tanh_normal=True,
                                    minibatch_advantage=False)
        common.update(on_policy_collected_frames_per_batch=frames, on_policy_n_envs_per_worker=envs,
                      on_policy_minibatch_size=frames, on_policy_n_minibatch_iters=2 if quick else 20)
    else:
        algo = MasacConfig(share_param_critic=True, num_qvalue_nets=2, loss_function="l2", delay_qvalue=True,
                           target_entropy="auto", discrete_target_entropy_weight=0.2, alpha_init=0.2,
                           min_alpha=None, max_alpha=None, fixed_alpha=True, scale_mapping="biased_softplus_1.0",
                           use_tanh_normal=True, coupled_discrete_values=True)
        common.update(off_policy_collected_frames_per_batch=frames, off_policy_n_envs_per_worker=envs,
                      off_policy_n_optimizer_steps=2 if quick else frames // 6, off_policy_train_batch_size=256,
                      off_policy_memory_size=1_000_000)
    return algo, common


def _latest_checkpoint(folder: Path) -> str | None:
    found = sorted(glob.glob(str(folder / "*" / "checkpoints" / "checkpoint_*.pt")),
                   key=lambda p: int(Path(p).stem.split("_")[1]))
    return found[-1] if found else None


def train(method: str, world: WorldConfig, evaders: list[str], budget: int, seed: int, out: str | Path,
          quick: bool = False, task: TaskClass | None = None) -> dict:
    """Train a baseline into `out` (BenchMARL's folder under out/benchmarl, policy.pt, the learning curve
    log.csv) for `budget` env steps; resumes from the newest checkpoint there. Returns the frames trained
    and the CPU split. `task`: another BenchMARL task of the same world and evaders (a benchmark's
    reference); by default PoolTask's."""
    out = Path(out)
    (out / "benchmarl").mkdir(parents=True, exist_ok=True)
    algo, changes = algorithm_setup(method, budget, world.horizon, quick)
    config = ExperimentConfig.get_from_yaml()
    frames_per_batch = changes.get("on_policy_collected_frames_per_batch",
                                   changes.get("off_policy_collected_frames_per_batch"))
    for key, value in dict(changes, sampling_device="cpu", train_device="cpu", buffer_device="cpu",
                           evaluation=False, render=False, loggers=[], create_json=False,
                           save_folder=str(out / "benchmarl"), restore_file=_latest_checkpoint(out / "benchmarl"),
                           checkpoint_interval=frames_per_batch * (1 if quick else 20), checkpoint_at_end=True,
                           keep_checkpoints_num=1).items():
        if not hasattr(config, key):
            raise ValueError(f"BenchMARL's ExperimentConfig has no field {key!r}")
        setattr(config, key, value)
    model = MlpConfig(num_cells=[64, 64], activation_class=torch.nn.Tanh, layer_class=torch.nn.Linear)
    task = task or PoolTask("POOL", {"world": world.to_dict(), "evaders": list(evaders)})
    meter = CostMeter()
    experiment = Experiment(task=task, algorithm_config=algo, model_config=model, critic_model_config=model,
                            seed=seed, config=config, callbacks=[meter, LearningCurve(out / "log.csv")])
    try:
        if experiment.total_frames < config.max_n_frames:
            experiment.run()
        policy = experiment.policy
        torch.save({"format": POLICY_FORMAT, "method": method, "policy": policy, "observation": world.observation,
                    "n_pursuers": world.n_pursuers}, out / "policy.pt")
        return dict(env_steps=int(experiment.total_frames), **meter.totals)
    finally:
        experiment.close()


class BenchmarlPursuer:
    """A trained BenchMARL policy behind the pursuer interface of sim/pursuers.py: deterministic actions
    (the mode of its TanhNormal), for the team size it was trained on."""

    def __init__(self, path: str | Path):
        data = torch.load(path, map_location="cpu", weights_only=False)
        if not isinstance(data, dict) or data.get("format") != POLICY_FORMAT:
            raise ValueError(f"{str(path)!r} is not a {POLICY_FORMAT} policy file")
        self.policy, self.n = data["policy"], data["n_pursuers"]
        self.name, self.observation = data["method"], data["observation"]

    def reset(self, batch_size: int) -> None:
        pass

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        b, n, _ = obs.shape
        if n != self.n:
            raise ValueError(f"{self.name} policy was trained for {self.n} pursuers, got {n}")
        td = TensorDict({GROUP: TensorDict({"observation": torch.as_tensor(obs, dtype=torch.float32)},
                                           batch_size=[b, n])}, batch_size=[b])
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return self.policy(td).get((GROUP, "action")).double().numpy()

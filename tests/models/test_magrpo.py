"""MAGRPO: advantages in both readings, config handling, a smoke run that resumes."""

import csv
import json
import math

import numpy as np
import pytest
import torch

from sharkswarm.models.magrpo import TrainConfig, group_advantages, make_config, train
from sharkswarm.models.policy import load_policy

torch.set_num_threads(1)


def test_advantage_readings():
    returns = np.array([[[1.0, 5.0], [3.0, 5.0], [2.0, 5.0]]])  # (groups=1, G=3, N=2)
    adv_env, zero_env = group_advantages(returns, TrainConfig(advantage="env", group_size=3))
    assert np.allclose(adv_env[0, :, 0], np.array([-1, 1, 0]) / (np.std([1, 3, 2]) + 1e-4))
    assert np.allclose(adv_env[0, :, 1], 0.0) and zero_env == 0.5  # agent 1's group has no signal
    adv_agent, zero_agent = group_advantages(returns, TrainConfig(advantage="agent", group_size=3))
    assert np.allclose(adv_agent.sum(axis=2), 0.0) and (adv_agent[0, :, 0] < 0).all() and zero_agent == 0.0


@pytest.mark.parametrize("field, value", [
    ("n_pursuers", 7), ("team_sizes", [2, 1]), ("boundary_weight", -1.0), ("encirclement_weight", float("nan")),
    ("distance_lead", -2.0), ("start", []), ("start", ["ring"]), ("eval_evaders", []), ("bc_teacher", "oracle"),
])
def test_a_bad_training_config_field_is_refused_naming_it(field, value):
    with pytest.raises(ValueError, match=f"^training config.{field}(\\[\\d\\])?: "):
        TrainConfig(**{field: value})


def test_discounted_reward_to_go_by_hand():
    from sharkswarm.models.magrpo import reward_to_go

    rewards = np.array([[1.0, 0.0, 2.0], [0.0, 12.0, 0.0]])
    assert np.allclose(reward_to_go(rewards, 1.0), [[3.0, 2.0, 2.0], [12.0, 12.0, 0.0]])
    assert np.allclose(reward_to_go(rewards, 0.5), [[1.5, 1.0, 2.0], [6.0, 12.0, 0.0]])
    for bad in (["discount=0"], ["discount=1.5"], ["discount=0.9", "returns=episode"]):
        with pytest.raises(ValueError, match="discount"):
            make_config("tiny", overrides=bad)


def test_config_layers_and_errors(tmp_path):
    cfg = make_config("paper", overrides=["advantage=agent", "policy.window=8", "lr=0.002"])
    assert (cfg.group_size, cfg.updates, cfg.horizon, cfg.advantage, cfg.policy.window, cfg.lr) == \
        (10, 600, 25, "agent", 8, 0.002)
    (tmp_path / "c.json").write_text(json.dumps({"epochs": 3, "policy": {"use_history": False}}))
    cfg = make_config("default", tmp_path / "c.json")
    assert cfg.epochs == 3 and not cfg.policy.use_history
    for bad, message in [(["advantage=team"], "advantage"), (["nope=1"], "training config: unknown key"),
                         (["policy.nope=1"], "policy: unknown key"), (["groups"], "key=value"),
                         (["n_pursuers=9"], "n_pursuers")]:
        with pytest.raises(ValueError, match=message):
            make_config("tiny", overrides=bad)
    with pytest.raises(ValueError, match="unknown preset"):
        make_config("huge")
    with pytest.raises(FileNotFoundError):
        make_config("tiny", tmp_path / "missing.toml")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ValueError, match="not valid json"):
        make_config("tiny", tmp_path / "bad.json")


def test_the_training_config_cannot_select_a_held_out_evader():
    from sharkswarm.sim.evaders import HELD_OUT_EVADERS

    for name in HELD_OUT_EVADERS:
        for key, value in (("evader", name), ("evader", f"heuristic+{name}"), ("eval_evaders", [name])):
            with pytest.raises(ValueError, match=f"{key}: evader '{name}' is held out"):
                make_config("tiny", overrides=[f"{key}={json.dumps(value) if isinstance(value, list) else value}"])
    cfg = make_config("tiny", overrides=["evader=juke+maxmin+gap+switch", 'eval_evaders=["juke"]'])
    assert cfg.evader == "juke+maxmin+gap+switch"


def test_start_layout_tracker_noise_and_contact_reach_the_training_world():
    from sharkswarm.models.magrpo import world_config
    from sharkswarm.sim.tracker_noise import MOCK_HIL

    default = world_config(make_config("tiny"))
    assert (default.start, default.tracker, default.contact) == ("uniform", None, False)
    wcfg = world_config(make_config("tiny", overrides=["start=lineup", "tracker_noise=2", "contact=true"]))
    assert (wcfg.start, wcfg.tracker, wcfg.contact) == ("lineup", MOCK_HIL.scaled(2.0), True)
    for bad, match in (("start=ring", r"training config.start\[0\]: must be one of"),
                       ("tracker_noise=-1", "training config.tracker_noise: must be >= 0"),
                       ("contact=2", "training config.contact: expected true or false")):
        with pytest.raises(ValueError, match=match):
            make_config("tiny", overrides=[bad])


def test_smoke_train_and_resume(tmp_path):
    cfg = make_config("tiny", overrides=["plot=true"])
    train(cfg, tmp_path, progress=False)
    rows = list(csv.DictReader((tmp_path / "log.csv").open()))
    assert len(rows) == cfg.updates
    for row in rows:
        for key in ("mean_return", "objective", "approx_kl", "entropy", "steps_per_s"):
            assert math.isfinite(float(row[key])), key
    assert any(float(r["approx_kl"]) > 0 for r in rows)  # the policy moved
    assert rows[-1]["eval_heuristic"] != ""
    for name in ("config.json", "curves.png", "checkpoint.pt", "policy.pt", "best.pt"):
        assert (tmp_path / name).is_file(), name
    assert "code_version" in json.loads((tmp_path / "config.json").read_text())
    before = {k: v.clone() for k, v in load_policy(tmp_path / "policy.pt").state_dict().items()}
    assert all(torch.isfinite(v).all() for v in before.values())
    longer = make_config("tiny", overrides=["updates=4", "plot=true"])
    with pytest.raises(ValueError, match="another config"):
        train(longer, tmp_path, progress=False)  # the checkpoint's config differs
    (tmp_path / "checkpoint.pt").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="corrupt"):
        train(cfg, tmp_path, progress=False)


def test_resume_continues_where_it_stopped(tmp_path):
    cfg = make_config("tiny", overrides=["updates=4", "checkpoint_every=2"])
    train(cfg, tmp_path / "full", progress=False)
    full = [r["mean_return"] for r in csv.DictReader((tmp_path / "full" / "log.csv").open())]
    assert train(cfg, tmp_path / "part", progress=False, stop_after=3)["updates"] == 3  # interrupted
    train(cfg, tmp_path / "part", progress=False)  # resumed
    assert [r["mean_return"] for r in csv.DictReader((tmp_path / "part" / "log.csv").open())] == full
    assert not (tmp_path / "full" / "curves.png").exists()  # the tiny preset draws no curves


def test_a_run_killed_after_its_checkpoint_logs_each_update_once_on_resume(tmp_path):
    cfg = make_config("tiny", overrides=["updates=4", "checkpoint_every=2"])
    train(cfg, tmp_path / "full", progress=False)
    full = [r["mean_return"] for r in csv.DictReader((tmp_path / "full" / "log.csv").open())]
    part = tmp_path / "part"
    train(cfg, part, progress=False, stop_after=2)
    at_two = (part / "checkpoint.pt").read_bytes()
    train(cfg, part, progress=False, stop_after=1)  # update 3 logged ...
    (part / "checkpoint.pt").write_bytes(at_two)  # ... then killed before its checkpoint
    train(cfg, part, progress=False)
    rows = list(csv.DictReader((part / "log.csv").open()))
    assert [r["update"] for r in rows] == ["1", "2", "3", "4"]
    assert [r["mean_return"] for r in rows] == full


def test_a_checkpoint_written_before_a_config_field_existed_resumes_at_its_default(tmp_path):
    cfg = make_config("tiny", overrides=["updates=4", "checkpoint_every=2"])
    train(cfg, tmp_path, progress=False, stop_after=2)
    ckpt = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    del ckpt["config"]["distance_reward"]  # as written by the code before that field
    torch.save(ckpt, tmp_path / "checkpoint.pt")
    assert train(cfg, tmp_path, progress=False)["updates"] == 4
    with pytest.raises(ValueError, match="another config"):  # not at its default: another run
        train(make_config("tiny", overrides=["updates=4", "distance_reward=nearest"]), tmp_path, progress=False)


def test_behaviour_cloning_reduces_the_imitation_loss(tmp_path):
    from sharkswarm.models.magrpo import bc_collect, bc_fit
    from sharkswarm.models.policy import TeamPolicy

    cfg = make_config("tiny", overrides=["bc_rounds=1", "bc_updates=25", "bc_envs=8", "bc_batch=8"])
    torch.manual_seed(0)
    team = TeamPolicy(cfg.policy, cfg.shared, cfg.n_pursuers)
    data = bc_collect(team, cfg, 0)
    assert data["obs"].shape[:3] == data["target"].shape[:3] == (8, 2, cfg.horizon)
    gen = torch.Generator().manual_seed(0)
    before = bc_fit(team, torch.optim.Adam(team.parameters(), lr=0.0), data, cfg, gen)["imitation_mse"]
    after = bc_fit(team, torch.optim.Adam(team.parameters(), lr=3e-3), data, cfg, gen)
    assert math.isfinite(after["imitation_mse"]) and math.isfinite(after["sigma"])
    assert after["imitation_mse"] < 0.7 * before


def test_train_with_the_warm_start(tmp_path):
    cfg = make_config("tiny", overrides=["bc_rounds=2", "updates=2"])
    train(cfg, tmp_path, progress=False)
    rows = list(csv.DictReader((tmp_path / "bc_log.csv").open()))
    assert len(rows) == 2 and all(math.isfinite(float(r["imitation_mse"])) for r in rows)
    assert (tmp_path / "bc.pt").is_file() and (tmp_path / "policy.pt").is_file()
    assert all(torch.isfinite(v).all() for v in load_policy(tmp_path / "policy.pt").state_dict().values())
    train(cfg, tmp_path, progress=False)  # resumes from the finished checkpoint without cloning again
    assert len(list(csv.DictReader((tmp_path / "bc_log.csv").open()))) == 2


def test_planner_teacher_labels_the_states_it_plans_from():
    from sharkswarm.models.magrpo import bc_collect, world_config
    from sharkswarm.models.policy import TeamPolicy
    from sharkswarm.sim.evaders import make_evader
    from sharkswarm.sim.planner import LookaheadPlanner
    from sharkswarm.sim.world import PoolWorld

    cfg = make_config("tiny", overrides=["bc_teacher=planner", "bc_envs=4", "horizon=3"])
    data = bc_collect(TeamPolicy(cfg.policy, cfg.shared, cfg.n_pursuers), cfg, 0)
    world = PoolWorld(world_config(cfg), 2, make_evader("heuristic"))  # the first half: the flee evader
    world.reset(np.random.SeedSequence([cfg.seed, 77_777, 0, 0]).generate_state(2, dtype=np.uint64))
    first = LookaheadPlanner(world.config, "heuristic").plan(world)
    np.testing.assert_allclose(data["target"][:2, :, 0].numpy(), first, atol=1e-6)
    with pytest.raises(ValueError, match="bc_teacher"):
        make_config("tiny", overrides=["bc_teacher=oracle"])


def test_rollout_teacher_plans_with_the_student_as_continuation():
    from sharkswarm.models.magrpo import bc_collect, world_config
    from sharkswarm.models.policy import LearnedPursuer, TeamPolicy
    from sharkswarm.sim.evaders import make_evader
    from sharkswarm.sim.planner import LookaheadPlanner
    from sharkswarm.sim.world import PoolWorld

    cfg = make_config("tiny", overrides=["bc_teacher=rollout", "bc_envs=4", "horizon=3"])
    torch.manual_seed(0)
    team = TeamPolicy(cfg.policy, cfg.shared, cfg.n_pursuers).eval()
    data = bc_collect(team, cfg, 1)  # a DAgger round: the student drives
    world = PoolWorld(world_config(cfg), 2, make_evader("heuristic"))
    world.reset(np.random.SeedSequence([cfg.seed, 77_777, 1, 0]).generate_state(2, dtype=np.uint64))
    planner, student = LookaheadPlanner(world.config, "heuristic"), LearnedPursuer(team)
    first = planner.plan(world, continuation=student)
    np.testing.assert_allclose(data["target"][:2, :, 0].numpy(), first, atol=1e-6)
    assert not np.allclose(first, LookaheadPlanner(world.config, "heuristic").plan(world))  # not Intercept's plan


def test_screening_starts_the_round_from_the_states_the_policy_fails_from(monkeypatch):
    from sharkswarm.models import magrpo
    from sharkswarm.models.policy import TeamPolicy
    from sharkswarm.sim.evaders import make_evader
    from sharkswarm.sim.world import PoolWorld

    cfg = make_config("tiny", overrides=["bc_envs=3", "bc_screen=8", "horizon=3", "evader=heuristic"])
    candidates = np.random.SeedSequence([cfg.seed, 77_777, 0, 0]).generate_state(8, dtype=np.uint64)
    captured = np.array([True, False, True, True, False, True, True, True])
    screened = []
    monkeypatch.setattr(magrpo, "policy_captures", lambda team, evader, wcfg, seeds: screened.append(seeds)
                        or captured)
    data = magrpo.bc_collect(TeamPolicy(cfg.policy, cfg.shared, cfg.n_pursuers).eval(), cfg, 0)
    np.testing.assert_array_equal(screened[0], candidates)  # every candidate is screened
    world = PoolWorld(magrpo.world_config(cfg), 3, make_evader("heuristic"))
    expected = world.reset(candidates[[1, 4, 0]])  # the two failures, then the first capture
    np.testing.assert_allclose(data["obs"][:, :, 0].numpy(), expected, atol=1e-6)
    with pytest.raises(ValueError, match="bc_screen"):
        make_config("tiny", overrides=["bc_screen=-1"])


def test_policy_captures_agrees_with_shark_policy_eval(tmp_path):
    from sharkswarm.models import magrpo
    from sharkswarm.models.evaluate import episode_seeds, evaluate
    from sharkswarm.models.policy import TeamPolicy, save_policy
    from sharkswarm.sim.world import WorldConfig

    torch.manual_seed(0)
    team = TeamPolicy(make_config("tiny").policy).eval()
    save_policy(team, tmp_path / "team.pt")
    wcfg = WorldConfig(horizon=40)
    captured = magrpo.policy_captures(team, "random", wcfg, episode_seeds(3, 16))
    np.testing.assert_array_equal(captured, evaluate(str(tmp_path / "team.pt"), "random", wcfg, 16, 3)[1].captured)


def test_fine_tuning_starts_from_the_given_policy(tmp_path):
    train(make_config("tiny", overrides=["updates=1"]), tmp_path / "a", progress=False)
    start = tmp_path / "a" / "policy.pt"
    cfg = make_config("tiny", overrides=["updates=1", "lr=1e-12", f"init_policy={start}"])  # the weights stay
    train(cfg, tmp_path / "b", progress=False)
    before, after = load_policy(start).state_dict(), load_policy(tmp_path / "b" / "policy.pt").state_dict()
    assert all(torch.allclose(before[k], after[k], atol=1e-6) for k in before)
    other = make_config("tiny", overrides=[f"init_policy={start}", "policy.window=5"])
    with pytest.raises(ValueError, match="does not fit"):
        train(other, tmp_path / "c", progress=False)
    with pytest.raises(FileNotFoundError):
        train(make_config("tiny", overrides=[f"init_policy={tmp_path / 'none.pt'}"]), tmp_path / "d", progress=False)


def test_variance_shares_sum_to_one_and_name_the_term_that_varies():
    from sharkswarm.models.magrpo import variance_shares

    rng = np.random.default_rng(0)
    terms = {"capture": rng.normal(0, 0.1, (3, 10, 2)), "distance": rng.normal(0, 1.0, (3, 10, 2)),
             "safety": np.zeros((3, 10, 2))}
    shares = variance_shares(terms, sum(terms.values()))
    assert sum(shares.values()) == pytest.approx(1.0)
    assert shares["distance"] > 0.9 and shares["safety"] == 0.0
    flat = {"capture": np.ones((1, 4, 2))}
    assert math.isnan(variance_shares(flat, flat["capture"])["capture"])


def test_diagnostic_columns_exist_and_sum(tmp_path):
    cfg = make_config("tiny", overrides=["eval_evaders=[\"heuristic\",\"random\"]"])
    train(cfg, tmp_path, progress=False)
    rows = list(csv.DictReader((tmp_path / "log.csv").open()))
    for row in rows:
        shares = [float(row[f"var_share_{k}"]) for k in ("capture", "distance", "safety")]
        assert sum(shares) == pytest.approx(1.0)
        assert 0.0 <= float(row["mean_speed"]) <= 0.2 + 1e-9  # the pursuers' top speed
        assert 0.0 <= float(row["success_rate"]) <= 1.0
    cpu = [float(r["cpu_s"]) for r in rows]
    assert cpu == sorted(cpu) and cpu[0] > 0
    assert rows[-1]["eval_heuristic"] != "" and rows[-1]["eval_random"] != ""


def test_reward_to_go_applied_actions_and_ego_layout(tmp_path):
    from sharkswarm.models import magrpo
    from sharkswarm.models.policy import TeamPolicy

    cfg = make_config("tiny", overrides=["returns=reward_to_go", "action_logp=applied", "noise_start=3.0",
                                         "policy.observation=ego-v2", "boundary_weight=0", "discount=0.9"])
    team = TeamPolicy(cfg.policy, cfg.shared, cfg.n_pursuers)
    batch, returns, diagnostics, _ = magrpo.collect(team, cfg, 0, noise_std=3.0)
    assert returns.shape == (cfg.groups, cfg.group_size, cfg.n_pursuers, cfg.horizon)
    assert batch["actions"].abs().max() <= cfg.policy.alpha  # the applied (clipped) actions are stored
    assert diagnostics["var_share_safety"] == 0.0
    adv, _ = magrpo.group_advantages(returns, cfg)
    assert np.allclose(adv.mean(axis=1), 0.0, atol=1e-6)  # normalised over the group at every step
    world = magrpo.PoolWorld(magrpo.world_config(cfg), 1)
    assert world.config.observation == "ego-v2" and world.config.boundary_weight == 0.0
    magrpo.train(cfg, tmp_path, progress=False)
    assert load_policy(tmp_path / "policy.pt").config.observation == "ego-v2"


def test_evaluation_builds_each_pursuers_layout(tmp_path):
    from sharkswarm.models.evaluate import evaluate
    from sharkswarm.models.policy import LearnedPursuer, PolicyConfig, TeamPolicy, save_policy
    from sharkswarm.sim.world import WorldConfig

    torch.manual_seed(0)
    team = TeamPolicy(PolicyConfig(window=4, observation="ego-v2"))
    save_policy(team, tmp_path / "ego.pt")
    ego_world = WorldConfig(horizon=10, observation="ego-v2")
    # a heuristic reads world-v1 whatever the world's layout: the same trials either way
    a, _ = evaluate("intercept", "random", ego_world, episodes=8)
    b, _ = evaluate("intercept", "random", WorldConfig(horizon=10), episodes=8)
    assert (a.successes, a.mean_steps_to_capture) == (b.successes, b.mean_steps_to_capture)
    # an ego-v2 policy is fed ego-v2 observations in a world-v1 world
    from sharkswarm.models import magrpo
    pursuer = LearnedPursuer(team)
    seen = []
    act = pursuer.act
    pursuer.act = lambda obs, **kw: (seen.append(obs), act(obs, **kw))[1]
    world = magrpo.PoolWorld(WorldConfig(horizon=3), 2)
    magrpo.rollout(pursuer, world, np.array([1, 2], dtype=np.uint64))
    world.reset(np.array([1, 2], dtype=np.uint64))
    assert np.allclose(seen[0], world.observe("ego-v2"))


def test_training_against_the_learned_evader_records_its_graph(tmp_path):
    import hashlib

    from sharkswarm.models.shipped import SHIPPED_EVADER

    cfg = make_config("tiny", overrides=["evader=heuristic+learned", 'eval_evaders=["learned","random"]'])
    train(cfg, tmp_path, progress=False)
    rows = list(csv.DictReader((tmp_path / "log.csv").open()))
    assert [r["evader"] for r in rows] == ["heuristic", "learned", "heuristic"]
    assert rows[-1]["eval_learned"] != "" and "eval_heuristic" not in rows[-1]
    graphs = json.loads((tmp_path / "config.json").read_text())["evader_graphs"]
    assert graphs == {"learned": hashlib.sha256(SHIPPED_EVADER.read_bytes()).hexdigest()}
    with pytest.raises(ValueError, match="unknown evader"):
        make_config("tiny", overrides=["evader=heuristic+ddpg"])


def test_annealed_learning_rate_falls_linearly(tmp_path):
    from sharkswarm.models import magrpo

    seen = []
    step = torch.optim.Adam.step

    def spy(self, *args, **kwargs):
        seen.append(self.param_groups[0]["lr"])
        return step(self, *args, **kwargs)

    cfg = make_config("tiny", overrides=["anneal_lr=true", "lr=0.003", "updates=3"])
    torch.optim.Adam.step = spy
    try:
        magrpo.train(cfg, tmp_path, progress=False)
    finally:
        torch.optim.Adam.step = step
    per_update = seen[:: cfg.epochs]
    assert per_update == pytest.approx([0.003, 0.002, 0.001])


def test_minibatches_split_each_epoch_over_disjoint_environments(monkeypatch):
    from sharkswarm.models import magrpo
    from sharkswarm.models.policy import TeamPolicy

    cfg = make_config("tiny", overrides=["minibatches=2", "group_size=4", "groups=1"])
    team = TeamPolicy(cfg.policy, cfg.shared, cfg.n_pursuers)
    optimizer = torch.optim.Adam(team.parameters(), lr=cfg.lr)
    batch, returns, _, _ = magrpo.collect(team, cfg, 0, 0.5)
    advantages = torch.as_tensor(group_advantages(returns, cfg)[0].reshape(4, -1), dtype=torch.float32)
    seen = []
    forward = type(team).forward
    monkeypatch.setattr(type(team), "forward",
                        lambda self, obs, *a, **kw: seen.append(obs.clone()) or forward(self, obs, *a, **kw))
    magrpo.ppo_update(team, optimizer, batch, advantages, cfg, 0.5)
    assert len(seen) == cfg.epochs * 2 and all(len(obs) == 2 for obs in seen)
    for first, second in zip(seen[::2], seen[1::2]):  # each epoch covers every environment once
        rows = torch.cat([first, second])
        assert all(any(torch.equal(row, env) for row in rows) for env in batch["obs"])
    with pytest.raises(ValueError, match="minibatches"):
        make_config("tiny", overrides=["minibatches=5", "group_size=4", "groups=1"])


def test_evaders_given_twice_get_twice_the_updates_and_the_noise_ends_at_its_floor(tmp_path):
    cfg = make_config("tiny", overrides=["evader=heuristic+learned+heuristic+learned+random", "updates=5",
                                         "noise_end=0.15"])
    train(cfg, tmp_path, progress=False)
    rows = list(csv.DictReader((tmp_path / "log.csv").open()))
    assert [r["evader"] for r in rows] == ["heuristic", "learned", "heuristic", "learned", "random"]
    assert [float(r["noise_std"]) for r in rows] == pytest.approx([0.5, 0.4125, 0.325, 0.2375, 0.15])


def test_evader_turns_by_group_mix_the_evaders_in_every_update_in_the_same_proportions():
    from sharkswarm.models.magrpo import group_evaders

    names = "heuristic+learned+heuristic+learned+random"
    by_update = make_config("tiny", overrides=[f"evader={names}", "groups=4"])
    by_group = make_config("tiny", overrides=[f"evader={names}", "groups=4", "evader_turns=group"])
    assert group_evaders(by_update, 1) == ["learned"] * 4
    assert group_evaders(by_group, 0) == ["heuristic", "learned", "heuristic", "learned"]
    assert group_evaders(by_group, 1) == ["random", "heuristic", "learned", "heuristic"]
    over_five = [e for u in range(5) for e in group_evaders(by_group, u)]
    assert [over_five.count(e) for e in ("heuristic", "learned", "random")] == [8, 8, 4]
    with pytest.raises(ValueError, match="evader_turns"):
        make_config("tiny", overrides=["evader_turns=episode"])


def test_training_with_the_evaders_mixed_in_each_update(tmp_path):
    cfg = make_config("tiny", overrides=["evader=heuristic+learned+random", "groups=3", "evader_turns=group"])
    train(cfg, tmp_path, progress=False)
    rows = list(csv.DictReader((tmp_path / "log.csv").open()))
    assert rows[0]["evader"] == "heuristic+learned+random" and math.isfinite(float(rows[-1]["mean_return"]))


def test_hard_starts_pick_each_groups_hardest_candidate_for_the_current_policy():
    from sharkswarm.models.magrpo import hard_starts, world_config
    from sharkswarm.models.policy import LearnedPursuer, TeamPolicy
    from sharkswarm.sim.evaders import make_evader
    from sharkswarm.sim.world import PoolWorld

    torch.manual_seed(0)
    cfg = make_config("tiny", overrides=["groups=3", "start_screen=6", "horizon=30", "evader=random+heuristic",
                                         "evader_turns=group"])
    team = TeamPolicy(cfg.policy, n_pursuers=2)
    evaders = ["random", "heuristic", "random"]
    starts = hard_starts(team, cfg, update=5, evaders=evaders)
    assert starts.pos.shape == (3, 3, 2)
    seeds = np.random.SeedSequence([cfg.seed, 5, 1]).generate_state(18, dtype=np.uint64)
    for g, evader in enumerate(evaders):  # each group's six candidates, played one by one
        outcomes = []
        for seed in seeds[6 * g: 6 * g + 6]:
            world = PoolWorld(world_config(cfg), 1, make_evader(evader))
            obs = world.reset([seed])
            start_pos = world.state.pos.copy()
            pursuer = LearnedPursuer(team)
            pursuer.reset(1)
            while not world.done.all():
                obs = world.step(pursuer.act(obs)).obs
            gap = np.linalg.norm(world.state.pos[0, :-1] - world.state.pos[0, -1], axis=-1).min()
            outcomes.append((not world.captured[0], gap if not world.captured[0] else world.t[0], start_pos))
        hardest = max(range(6), key=lambda k: outcomes[k][:2])
        np.testing.assert_array_equal(starts.pos[g], outcomes[hardest][2][0])
    with pytest.raises(ValueError, match="start_screen"):
        make_config("tiny", overrides=["start_screen=-1"])


def test_correlated_exploration_noise_keeps_the_marginal_and_persists(monkeypatch):
    from sharkswarm.models import magrpo
    from sharkswarm.models.policy import TeamPolicy

    torch.manual_seed(0)
    xi, steps = None, []
    for _ in range(40):
        xi = magrpo.ar1_noise(xi, 0.9, torch.zeros(20_000))
        steps.append(xi)
    xi = torch.stack(steps)
    assert xi[0].std() == pytest.approx(1, abs=0.03) and xi[-1].std() == pytest.approx(1, abs=0.03)
    assert float((xi[:-1] * xi[1:]).mean()) == pytest.approx(0.9, abs=0.02)
    assert float((xi[:-5] * xi[5:]).mean()) == pytest.approx(0.9**5, abs=0.03)
    # in training: with μ = 0 and a negligible σ the applied noise is ν ξ_t (ν = noise_start at update 0)
    monkeypatch.setattr(TeamPolicy, "step", lambda self, obs, state: (torch.zeros(*obs.shape[:2], 2),
                                                                      torch.full((*obs.shape[:2], 2), 1e-4), state))
    for rho, lag1 in ((0.95, 0.95), (0.0, 0.0)):
        cfg = make_config("tiny", overrides=["group_size=50", "groups=4", "horizon=30", "noise_start=0.5",
                                             f"noise_correlation={rho}"])
        team = TeamPolicy(cfg.policy, cfg.shared, cfg.n_pursuers)
        batch, *_ = magrpo.collect(team, cfg, 0, noise_std=0.5)
        a = batch["actions"][:, :, :8]  # (B, N, T, 2), before any episode ends
        assert float(a.std()) == pytest.approx(0.5, abs=0.03)
        assert float((a[:, :, :-1] * a[:, :, 1:]).mean() / a.var()) == pytest.approx(lag1, abs=0.05)
    with pytest.raises(ValueError, match="noise_correlation"):
        make_config("tiny", overrides=["noise_correlation=1.0"])


def test_policy_average_is_the_moving_average_of_the_weights_and_leaves_training_alone(tmp_path, monkeypatch):
    from sharkswarm.models import magrpo

    after_each_update = []
    ppo_update = magrpo.ppo_update

    def spy(team, *args, **kwargs):
        stats = ppo_update(team, *args, **kwargs)
        after_each_update.append({k: v.clone() for k, v in team.state_dict().items()})
        return stats

    monkeypatch.setattr(magrpo, "ppo_update", spy)
    beta = 0.6
    averaged = make_config("tiny", overrides=["updates=4", f"policy_average={beta}"])
    train(averaged, tmp_path / "a", progress=False, stop_after=2)  # interrupted and resumed
    train(averaged, tmp_path / "a", progress=False)
    weights = after_each_update[:]
    train(make_config("tiny", overrides=["updates=4"]), tmp_path / "plain", progress=False)
    assert all(torch.equal(weights[k][name], after_each_update[4 + k][name]) for k in range(4) for name in weights[0])
    expected = {name: w.clone() for name, w in weights[0].items()}  # θ̄ = θ after the first update
    for w in weights[1:]:
        expected = {name: beta * expected[name] + (1 - beta) * w[name] for name in expected}
    for saved in ("policy.pt", "best.pt"):  # best.pt: the only evaluation is after the last update
        got = load_policy(tmp_path / "a" / saved).state_dict()
        assert all(torch.allclose(got[name], expected[name], atol=1e-6) for name in expected)
    assert any(not torch.equal(got[name], weights[-1][name]) for name in expected)  # not θ itself
    with pytest.raises(ValueError, match="policy_average"):
        make_config("tiny", overrides=["policy_average=1.0"])


def test_checkpoint_every_0_checkpoints_only_at_the_end(tmp_path):
    cfg = make_config("tiny", overrides=["checkpoint_every=0", "updates=3"])
    train(cfg, tmp_path, progress=False)
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=False)["update"] == 3


def test_start_layouts_take_turns_after_every_team_size():
    from sharkswarm.models import magrpo

    cfg = make_config("tiny", overrides=["team_sizes=2,3", "start=uniform,lineup"])
    assert [magrpo.update_plan(cfg, u)[::2] for u in range(5)] == [
        (2, "uniform"), (3, "uniform"), (2, "lineup"), (3, "lineup"), (2, "uniform")]
    assert magrpo.world_config(cfg, 3, "lineup").start == "lineup"


def test_team_sizes_take_turns_with_about_as_many_pursuer_steps_each(tmp_path):
    from sharkswarm.models import magrpo

    cfg = make_config("tiny", overrides=["team_sizes=2,6,3", "groups=3", "updates=3"])
    plans = [magrpo.update_plan(cfg, u)[:2] for u in range(4)]
    assert plans == [(2, 3), (6, 1), (3, 2), (2, 3)]
    team = magrpo.TeamPolicy(cfg.policy, cfg.shared, cfg.n_pursuers)
    for update, (n, groups) in enumerate(plans[:3]):
        batch, returns, _, _ = magrpo.collect(team, cfg, update, 0.5)
        assert batch["obs"].shape[:2] == (groups * cfg.group_size, n) and returns.shape[:3] == (groups, cfg.group_size, n)
    train(cfg, tmp_path, progress=False)  # one network trains on every size
    with pytest.raises(ValueError, match="shared"):
        make_config("tiny", overrides=["team_sizes=2,3", "shared=false"])

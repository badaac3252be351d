"""The population loop: the meta-strategy, the round's configs, a tiny run that resumes."""

import csv
import json

import pytest

from sharkswarm.models import population
from sharkswarm.models.population import interleave, make_population_config, meta_strategy


def test_the_meta_strategy_weighs_losses_but_keeps_every_member():
    turns = meta_strategy({"heuristic": 0.98, "random": 1.0, "learned:r0.onnx": 0.4}, uniform_share=0.5, slots=24)
    assert sum(turns.values()) == 24 and min(turns.values()) >= 1
    assert turns["learned:r0.onnx"] > turns["heuristic"] >= turns["random"]
    # all alike: the uniform share
    assert meta_strategy({"a": 0.9, "b": 0.9, "c": 0.9}, 0.5, 12) == {"a": 4, "b": 4, "c": 4}
    assert meta_strategy({"a": 0.9, "b": 0.9, "c": 0.9}, 0.5, 2) == {"a": 1, "b": 1, "c": 1}  # one turn each at least


def test_interleave_spreads_each_members_turns():
    assert interleave({"a": 3, "b": 1}) == "a+b+a+a"
    assert interleave({"a": 2, "b": 2, "c": 1}) == "a+b+c+a+b"


def test_config_checks_seeds_and_training_overrides():
    cfg = make_population_config(["rounds=2", "train.lr=1e-4"])
    assert cfg.rounds == 2 and cfg.train == {"lr": "1e-4"}
    with pytest.raises(ValueError, match="exploitability test"):
        make_population_config(["response_seed=70", "rounds=10"])
    with pytest.raises(ValueError, match="exploitability test"):
        make_population_config(["response_seed=70", "rounds=3", "responses=3"])  # seeds 70 … 78
    assert population.response_config(make_population_config(["responses=2"]), 3, "intercept", 1).seed == 1007
    with pytest.raises(ValueError, match="lr"):
        make_population_config(["train.lr=abc"])
    with pytest.raises(ValueError, match="held out|training"):
        make_population_config(["base_evaders=heuristic,wall"])


@pytest.mark.slow
def test_a_tiny_population_run_resumes_and_records_every_round(tmp_path):
    overrides = ["rounds=2", "responses=2", "response_steps=40", "updates=2", "eval_episodes=4", "test_episodes=4", "slots=6",
                 "base_evaders=heuristic,random", "target=1.0",
                 "train.group_size=4", "train.groups=2", "train.horizon=8", "train.eval_episodes=4",
                 "train.eval_horizon=8", "train.team_sizes=2,3", "train.start_screen=2", "train.policy.window=4"]
    from sharkswarm.models.magrpo import make_config, train

    train(make_config("tiny", overrides=["policy.observation=ego-v2"]), tmp_path / "init", progress=False)
    cfg = make_population_config(overrides + [f"init_policy={tmp_path / 'init' / 'policy.pt'}"])
    rows = population.run_population(cfg, tmp_path / "pop", progress=False)
    assert [r["round"] for r in rows] == [0, 1]
    assert (tmp_path / "pop" / "round_1" / "response.onnx").exists()
    assert (tmp_path / "pop" / "round_1" / "response_1.onnx").exists()
    caught = [json.loads((tmp_path / "pop" / "round_0" / f).read_text())["rate"] for f in ("exploit.json", "exploit_1.json")]
    assert rows[0]["response_catch"] == min(caught)  # the round's strongest best response
    assert len(rows[0]["response"].split(";")) == 2
    assert len(list(csv.DictReader((tmp_path / "pop" / "rounds.csv").open()))) == 2
    again = population.run_population(cfg, tmp_path / "pop", progress=False)  # everything there: skipped
    assert again == rows


def test_exploitability_trains_one_fresh_evader_per_seed_and_skips_finished_ones(tmp_path):
    records = population.exploitability("intercept", tmp_path, seeds=(5, 6), steps=30, episodes=4, progress=False)
    assert [r["seed"] for r in records] == [5, 6] and all(0 <= r["rate"] <= 1 for r in records)
    assert (tmp_path / "seed_6" / "evader.onnx").exists()
    assert population.exploitability("intercept", tmp_path, seeds=(5, 6), steps=30, episodes=4,
                                     progress=False) == records

"""tools/scratch_ablation.py: a row's runs stop at --stop-at and carry on without it."""

import argparse
import csv

from sharkswarm.tools import scratch_ablation


def test_a_run_stopped_at_an_update_carries_on_where_it_stopped(tmp_path, monkeypatch):
    monkeypatch.setitem(scratch_ablation.ROWS, "tiny_row", ("tiny", ["updates=4"]))
    args = lambda stop_at: argparse.Namespace(rows=["tiny_row"], seeds=[3], updates=0, stop_at=stop_at, root=tmp_path)
    out = scratch_ablation.run_dir(tmp_path, "tiny_row", 3)
    scratch_ablation.train_rows(args(2))
    assert scratch_ablation.updates_done(out) == 2 and not (out / "policy.pt").exists()
    scratch_ablation.train_rows(args(2))  # already there: nothing more
    assert scratch_ablation.updates_done(out) == 2
    scratch_ablation.train_rows(args(0))
    assert (out / "policy.pt").is_file()
    assert [int(r["update"]) for r in csv.DictReader((out / "log.csv").open())] == [1, 2, 3, 4]


def test_every_row_builds_a_config_and_the_runs_made_before_the_recipe_keep_theirs():
    from sharkswarm.models.magrpo import make_config

    configs = {row: make_config(preset, overrides=overrides) for row, (preset, overrides) in scratch_ablation.ROWS.items()}
    recipe = make_config("scratch").to_dict()
    assert configs["learned_half"].to_dict() == recipe  # the candidate that became the recipe
    # the recipe before it (flee / learned / random 40 / 40 / 20 %), and its other candidate
    earlier = configs["two_epochs"].to_dict()
    assert {k for k, v in earlier.items() if v != recipe[k]} == {"evader"}
    assert earlier["evader"] == "heuristic+learned+heuristic+learned+random"
    assert {k for k, v in configs["minibatches_8"].to_dict().items() if v != earlier[k]} == {"minibatches"}
    # the recipe before those, and its candidate (runs/cand/long_anneal, runs/cand/policy_average)
    before = {**earlier, "epochs": 4, "updates": 700}
    assert configs["long_anneal"].to_dict() == before
    assert {k for k, v in configs["policy_average"].to_dict().items() if v != before[k]} == {"policy_average"}
    old = {**earlier, "epochs": 4, "updates": 500, "anneal_lr": False}
    assert configs["constant_lr_500"].to_dict() == old
    assert {k for k, v in configs["no_discount"].to_dict().items() if v != old[k]} == {"discount"}
    before_additions = configs["before_additions"].to_dict()
    assert {k for k, v in configs["before_mixing"].to_dict().items() if v != before_additions[k]} == {
        "evader_turns", "eval_every", "eval_episodes"}
    assert (configs["anneal_lr"].updates, configs["anneal_lr"].anneal_lr) == (500, True)
    assert (configs["constant_lr_700"].updates, configs["constant_lr_700"].anneal_lr) == (700, False)


def test_the_late_mean_averages_the_periodic_evaluations_from_an_update_on(tmp_path):
    import pytest

    log_csv = tmp_path / "log.csv"
    with log_csv.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["update", "cpu_s", "eval_learned", "eval_random"])
        writer.writerows([[1, 1.0, 0.5, 0.9], [2, 2.0, "", ""], [3, 3.0, 0.7, 1.0], [4, 4.0, 0.9, 0.8]])
    means, count = scratch_ablation.late_means(log_csv, 3, ["learned", "random"])
    assert count == 2 and means == pytest.approx({"learned": 0.8, "random": 0.9})
    with pytest.raises(ValueError, match="no periodic evaluation at update >= 5"):
        scratch_ablation.late_means(log_csv, 5, ["learned"])

"""`shark-policy eval` / `demo`: Wilson intervals, seeded trials, JSON keys, plots, errors."""

import json

import pytest

from sharkswarm.models.cli import main
from sharkswarm.models.evaluate import episode_seeds, evaluate, wilson_interval
from sharkswarm.sim.world import WorldConfig


@pytest.mark.parametrize("k,n,low,high", [(0, 10, 0.0, 0.27753), (10, 10, 0.72247, 1.0), (5, 10, 0.23659, 0.76341),
                                          (95, 100, 0.88825, 0.97846)])
def test_wilson_interval(k, n, low, high):
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(low, abs=1e-5) and hi == pytest.approx(high, abs=1e-5)


def test_evaluation_is_seeded():
    cfg = WorldConfig(horizon=30)
    a, trials = evaluate("intercept", "random", cfg, episodes=12, seed=5)
    b, _ = evaluate("intercept", "random", cfg, episodes=12, seed=5)
    assert a == b
    assert trials.positions.shape[1:] == (12, 3, 2)
    assert a.successes == int(trials.captured.sum())
    assert a.ci_low <= a.success_rate <= a.ci_high
    assert len(set(episode_seeds(5, 12).tolist())) == 12


def test_eval_cli_writes_json_and_plot(tmp_path, capsys):
    out, png = tmp_path / "r.json", tmp_path / "r.png"
    rc = main(["eval", "--pursuer", "pure_pursuit", "--evader", "random", "--pursuers", "3", "--episodes", "8",
               "--seed", "1", "--horizon", "40", "--json", str(out), "--plot", str(png)])
    assert rc == 0
    data = json.loads(out.read_text())
    assert {"success_rate", "ci_low", "ci_high", "mean_steps_to_capture", "episodes"} <= set(data)
    assert data["episodes"] == 8 and data["pursuers"] == 3
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "success" in capsys.readouterr().out


def test_demo_prints_the_outcome(tmp_path, capsys):
    png = tmp_path / "demo.png"
    assert main(["demo", "--out", str(png)]) == 0
    text = capsys.readouterr().out
    assert ("captured after" in text or "escaped" in text) and png.exists()


def test_unknown_pursuer_and_evader_are_clear_errors(capsys):
    assert main(["eval", "--pursuer", "no_such_policy.pt", "--evader", "random", "--episodes", "2"]) == 2
    assert "no_such_policy.pt" in capsys.readouterr().err
    assert main(["eval", "--pursuer", "intercept", "--evader", "ddpg"]) == 2
    assert "unknown evader 'ddpg'" in capsys.readouterr().err
    assert main(["eval", "--pursuer", "intercept", "--pursuers", "9", "--episodes", "2"]) == 2
    assert "n_pursuers" in capsys.readouterr().err


def test_planner_continuing_with_a_policy_file(tmp_path, capsys):
    from sharkswarm.models.policy import PolicyConfig, TeamPolicy, save_policy

    path = tmp_path / "p.pt"
    save_policy(TeamPolicy(PolicyConfig(window=4), True, 2), path)
    config = WorldConfig(n_pursuers=2, horizon=4)
    result, _ = evaluate(f"planner:{path}", "heuristic", config, episodes=2, seed=0)
    assert result.pursuer == f"planner:{path}" and result.episodes == 2
    assert main(["eval", "--pursuer", "planner:intercept", "--episodes", "2"]) == 2  # nothing to fork
    assert "only continue with a .pt policy" in capsys.readouterr().err
    assert main(["eval", "--pursuer", "planner:none.pt", "--episodes", "2"]) == 2
    assert "none.pt" in capsys.readouterr().err


def test_eval_against_the_shipped_learned_evader(tmp_path, capsys):
    assert main(["eval", "--pursuer", "intercept", "--evader", "learned", "--episodes", "6", "--seed", "3",
                 "--json", str(tmp_path / "r.json")]) == 0
    assert "vs learned" in capsys.readouterr().out
    assert json.loads((tmp_path / "r.json").read_text())["evader"] == "learned"
    assert main(["eval", "--pursuer", "intercept", "--evader", f"learned:{tmp_path / 'none.onnx'}",
                 "--episodes", "2"]) == 2
    assert "none.onnx" in capsys.readouterr().err


def test_table_prints_every_cell_with_its_interval(tmp_path, capsys):
    out = tmp_path / "cells.json"
    assert main(["table", "--pursuer", "intercept", "pure_pursuit", "--evader", "random", "--teams", "2", "3",
                 "--episodes", "3", "--horizon", "5", "--json", str(out)]) == 0
    rows = capsys.readouterr().out.splitlines()[3:]
    assert len(rows) == 4 and rows[0].startswith("| intercept | 2 | uniform | random | ")
    assert len(json.loads(out.read_text())) == 4


def test_eval_json_carries_the_start_layout_tracker_profile_and_contacts(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["eval", "--pursuer", "intercept", "--evader", "juke", "--episodes", "6", "--horizon", "30",
                 "--start", "corners", "--tracker-noise", "2", "--contact", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["start"] == "corners" and data["contact"] is True
    assert data["tracker_noise"]["position_std"] > 0 and set(data["tracker_noise"]) == {
        "position_std", "heading_std", "dropout", "latency_steps"}
    assert data["mean_contacts"] >= 0 and 0 <= data["episodes_with_contact"] <= 6
    assert "start corners" in capsys.readouterr().out
    assert main(["eval", "--pursuer", "intercept", "--evader", "wall", "--episodes", "2", "--json", str(out)]) == 0
    data = json.loads(out.read_text())  # a held-out evader evaluates; the defaults are today's world
    assert (data["evader"], data["start"], data["tracker_noise"], data["contact"], data["mean_contacts"]) == (
        "wall", "uniform", None, False, None)
    assert main(["eval", "--pursuer", "intercept", "--start", "ring"]) == 2
    assert "--start" in capsys.readouterr().err
    assert main(["table", "--pursuer", "intercept", "--evader", "juke", "--episodes", "2", "--horizon", "4",
                 "--start", "lineup", "centre"]) == 0
    rows = capsys.readouterr().out.splitlines()[3:]
    assert [row.split(" | ")[2] for row in rows] == ["lineup", "centre"]


def test_contact_counts_are_per_episode_and_seeded():
    cfg = WorldConfig(horizon=40, contact=True, n_pursuers=4, start="lineup")
    a, trials = evaluate("intercept", "heuristic", cfg, episodes=10, seed=3)
    b, _ = evaluate("intercept", "heuristic", cfg, episodes=10, seed=3)
    assert a == b and trials.contacts.shape == (10,)
    assert a.mean_contacts == pytest.approx(trials.contacts.mean())
    assert a.episodes_with_contact == int((trials.contacts > 0).sum())


def test_torch_runs_on_the_threads_asked_only_for_a_torch_pursuer(tmp_path, monkeypatch):
    torch = pytest.importorskip("torch")
    from sharkswarm.models.policy import PolicyConfig, TeamPolicy, save_policy

    path = tmp_path / "p.pt"
    save_policy(TeamPolicy(PolicyConfig(window=4), True, 2), path)
    calls = []
    monkeypatch.setattr(torch, "set_num_threads", calls.append)
    assert main(["eval", "--pursuer", "intercept", "--episodes", "2", "--horizon", "4"]) == 0
    assert calls == []  # a heuristic: torch is not the engine
    assert main(["eval", "--pursuer", str(path), "--episodes", "2", "--horizon", "4"]) == 0
    assert calls == [1]  # one thread by default
    assert main(["table", "--pursuer", "intercept", str(path), "--evader", "random", "--episodes", "2",
                 "--horizon", "4", "--threads", "2"]) == 0
    assert calls == [1, 2]
    assert main(["eval", "--pursuer", str(path), "--episodes", "2", "--horizon", "4", "--threads", "0"]) == 0
    assert calls == [1, 2]  # 0: torch's default, left alone

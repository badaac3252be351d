"""The experiment suite: its cells, equal budgets, results and plots from `--quick`, resuming, and Ray."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from sharkswarm.experiments import suite
from sharkswarm.experiments.cells import Cell

pytest.importorskip("benchmarl", reason="needs the experiments extra")


def test_experiments_name_their_cells():
    fig4 = suite.experiment_cells("fig4")
    assert len(fig4) == 12 and {c.method for c in fig4} == {"m2grpo", "happo", "mappo", "masac"}
    assert suite.experiment_cells("fig5") == fig4  # the same cells, another measure
    fig6 = suite.experiment_cells("fig6")
    assert len(fig6) == 4 * (3 + 4) and {c.n_pursuers for c in fig6} == {2, 3, 4, 5, 6}
    table1 = suite.experiment_cells("table1")
    assert {c.variant for c in table1} == {"full", "no_history", "no_relation", "no_relation_strict", "mlp"}
    assert len(suite.experiment_cells("all")) == 12 + (28 - 9) + (15 - 3)  # shared cells run once
    with pytest.raises(ValueError, match="variant"):
        Cell("mappo", 2, 1, "full")
    with pytest.raises(ValueError, match="n_pursuers"):
        Cell("m2grpo", 7, 1, "full")
    with pytest.raises(ValueError, match="unknown experiment"):
        suite.experiment_cells("fig7")


@pytest.mark.parametrize("field, value", [("method", "qmix"), ("n_pursuers", 1), ("n_pursuers", 2.0), ("seed", -1),
                                         ("variant", 3)])
def test_a_bad_cell_field_is_refused_naming_it(field, value):
    with pytest.raises(ValueError, match=f"^cell.{field}: "):
        Cell(**{"method": "m2grpo", "n_pursuers": 2, "seed": 1, "variant": "full", field: value})


def test_summary_pools_the_seeds():
    def record(seed, successes, mean, std):
        e = dict(successes=successes, episodes=10, success_rate=successes / 10, mean_steps_to_capture=mean,
                 steps_std=std)
        return dict(cell=dict(method="mappo", variant="", n_pursuers=2, seed=seed), evaluation={"learned": e},
                    train_cpu_s=1.0, train_wall_s=2.0, peak_rss_mib=3.0, env_steps=4)

    steps = [np.array([10.0, 20.0, 30.0]), np.array([40.0, 50.0])]
    rows = suite.summarise([record(1, 3, steps[0].mean(), steps[0].std(ddof=1)),
                            record(2, 2, steps[1].mean(), steps[1].std(ddof=1))])
    (row,) = rows
    every = np.concatenate(steps)
    assert row["successes"] == 5 and row["episodes"] == 20 and row["seed_rates"] == [0.3, 0.2]
    assert row["mean_steps"] == pytest.approx(every.mean())
    assert row["steps_ci"] == pytest.approx(1.96 * every.std(ddof=1) / len(every) ** 0.5)


@pytest.mark.timeout(900)  # four cell processes (≈ 15 CPU s each, mostly imports and set-up) on two cores
def test_quick_suite_writes_every_output_and_skips_finished_cells(tmp_path, capsys):
    from sharkswarm.models.cli import main

    out = tmp_path / "exp"
    args = ["experiment", "fig4", "--quick", "--seeds", "1", "--jobs", "2", "--out", str(out)]
    assert main(args) == 0
    doc = json.loads((out / "fig4.json").read_text())
    assert len(doc["cells"]) == 4 and doc["quick"]
    budgets = {r["id"]: (r["env_steps"], r["budget_env_steps"]) for r in doc["cells"]}
    assert len(set(budgets.values())) == 1, budgets  # every method trained on the same env-step budget
    for r in doc["cells"]:
        assert set(r["evaluation"]) == {"learned", "random", "heuristic"}
        assert all(e["episodes"] == 16 and e["seed"] == 2026 for e in r["evaluation"].values())
        assert r["train_cpu_s"] > 0 and r["peak_rss_mib"] > 50 and r["code_version"]
    for suffix in ("csv", "png", "md"):
        assert (out / f"fig4.{suffix}").stat().st_size > 0
    assert "| MASAC | 2 | learned |" in (out / "fig4.md").read_text()
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("cells/*/result.json")}
    assert main(args) == 0  # finished cells are not run again
    assert stamps == {p: p.stat().st_mtime_ns for p in out.glob("cells/*/result.json")}
    assert main(["experiment", "fig4", "--quick", "--jobs", "0", "--out", str(tmp_path / "x")]) == 2
    assert "Invalid value for '--jobs'" in capsys.readouterr().err


# A local Ray instance in its own process, kept to the loopback (the variable is read when ray is imported; by
# default Ray binds its servers to the node's address), shut down when its standard input closes.
RAY_HEAD = ("import os, sys; os.environ['RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER'] = '0'; import ray; "
            "ray.init(num_cpus=2, include_dashboard=False); print(ray.get_runtime_context().gcs_address, flush=True); "
            "sys.stdin.read(); ray.shutdown()")


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_quick_suite_through_a_local_ray_cluster(tmp_path):
    """A local Ray instance (2 CPUs, loopback only, no dashboard); the suite connects to it by address from
    its own process and runs table1's cells as Ray tasks; the instance is shut down on every path."""
    env = dict(os.environ, RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0")
    head = subprocess.Popen([sys.executable, "-c", RAY_HEAD], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, env=env)
    try:
        address = head.stdout.readline().strip()
        assert address.startswith("127.0.0.1:"), address
        run = subprocess.run([sys.executable, "-m", "sharkswarm.models.cli", "experiment", "table1", "--quick",
                              "--seeds", "1", "--ray", address, "--out", str(tmp_path)],
                             capture_output=True, text=True, timeout=1500, env=env)
    finally:
        head.stdin.close()
        try:
            head.wait(timeout=120)
        except subprocess.TimeoutExpired:
            head.kill()
            head.wait()
    assert run.returncode == 0, run.stderr[-3000:]
    doc = json.loads((tmp_path / "table1.json").read_text())
    assert sorted(r["cell"]["variant"] for r in doc["cells"]) == sorted(suite.ABLATIONS)
    assert (tmp_path / "table1.png").is_file()

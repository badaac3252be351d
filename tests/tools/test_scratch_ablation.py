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

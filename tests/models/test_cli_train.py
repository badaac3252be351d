"""`shark-policy train` and `shark-policy eval --pursuer FILE.pt`."""

import subprocess
import sys

import torch

from sharkswarm.models.cli import main

torch.set_num_threads(1)


def test_train_then_eval_the_policy_file(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--preset", "tiny", "--out", str(out), "--quiet", "updates=2"]) == 0
    assert (out / "policy.pt").is_file()
    said = capsys.readouterr().out  # the files it names exist (the tiny preset draws no curves)
    assert f"policy: {out}/policy.pt" in said and "curves" not in said and not (out / "curves.png").exists()
    assert main(["eval", "--pursuer", str(out / "policy.pt"), "--episodes", "4", "--horizon", "5"]) == 0
    assert "policy.pt ×2 vs heuristic: success" in capsys.readouterr().out


def test_clear_errors(tmp_path, capsys):
    (tmp_path / "bad.pt").write_bytes(b"\x00garbage")
    assert main(["eval", "--pursuer", str(tmp_path / "bad.pt"), "--episodes", "2"]) == 2
    assert main(["eval", "--pursuer", str(tmp_path / "none.pt"), "--episodes", "2"]) == 2
    assert main(["train", "--preset", "tiny", "--out", str(tmp_path / "r"), "epochs=0"]) == 2
    err = capsys.readouterr().err
    assert "not a readable checkpoint" in err and "neither a heuristic" in err and "epochs" in err


def test_heuristic_eval_does_not_import_torch():
    code = ("import sys; from sharkswarm.models.cli import main; "
            "main(['eval', '--pursuer', 'intercept', '--episodes', '2', '--horizon', '3']); "
            "assert 'torch' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)

"""Run folders are self-contained; replay --check names a damaged file; --start seeks; bad --speed is refused."""

import shutil

import cv2
import pytest

from sharkswarm.runtime.shell.cli import main
from sharkswarm.runtime.config import load_config, mock_config
from sharkswarm.runtime.run.episodes import Run
from sharkswarm.runtime.record.recording import (BUS_FILE, CONFIG_FILE, FRAMES_FILE, POLICY_FILE, POLICY_SHA_FILE,
                                          VIDEO_FILE, RecordingError, read_frame_index, sha256)
from sharkswarm.runtime.record.replay import replay


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, policy_path):
    """A two-episode mock run folder (2 s horizon)."""
    folder = tmp_path_factory.mktemp("run") / "run"
    config = mock_config(2, policy={"pursuer": str(policy_path)}, pool={"horizon_s": 2.0})
    with Run(config, folder, print_fn=lambda s: None) as run:
        run.run(2)
    return folder


@pytest.fixture
def run_dir(recorded, tmp_path):
    """A copy of the recorded run folder, somewhere else (as after a reinstall or a move)."""
    return shutil.copytree(recorded, tmp_path / "moved")


def test_a_run_folder_is_self_contained(run_dir, policy_path):
    config = load_config(run_dir / CONFIG_FILE)
    assert config.policy.pursuer == POLICY_FILE and config.path(config.policy.pursuer) == run_dir / POLICY_FILE
    assert (run_dir / POLICY_SHA_FILE).read_text().split() == [sha256(policy_path), POLICY_FILE]
    report = replay(run_dir, check=True)
    assert report.identical, report.text()


def test_a_changed_policy_is_refused_naming_it(run_dir):
    with open(run_dir / POLICY_FILE, "ab") as f:
        f.write(b"\0")
    with pytest.raises(RecordingError, match=f"{POLICY_FILE}: sha256 .* differs"):
        replay(run_dir, check=True)


def _rewrite_video(run_dir, keep: int) -> None:
    capture = cv2.VideoCapture(str(run_dir / VIDEO_FILE))
    frames = []
    while len(frames) < keep and (ok_image := capture.read())[0]:
        frames.append(ok_image[1])
    capture.release()
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(run_dir / VIDEO_FILE), cv2.VideoWriter_fourcc(*"FFV1"), 20.0, (w, h), isColor=False)
    for image in frames:
        writer.write(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY))
    writer.release()


def _check_fails_naming(run_dir, capsys, *words) -> str:
    assert main(["replay", str(run_dir), "--check"]) == 1
    out = capsys.readouterr().out
    assert "damaged recording" in out and all(w in out for w in words), out
    return out


def test_check_fails_on_a_truncated_video(run_dir, capsys):
    rows = len(read_frame_index(run_dir))
    _rewrite_video(run_dir, rows // 3)
    _check_fails_naming(run_dir, capsys, str(run_dir / VIDEO_FILE), f"holds {rows // 3} frames",
                        f"{FRAMES_FILE} lists {rows}", "truncated")


def test_check_fails_on_a_frame_index_that_disagrees_with_the_video(run_dir, capsys):
    lines = (run_dir / FRAMES_FILE).read_text().splitlines()
    (run_dir / FRAMES_FILE).write_text("\n".join(lines[:-5]) + "\n")
    _check_fails_naming(run_dir, capsys, str(run_dir / FRAMES_FILE), "disagrees with the video")


def test_check_fails_on_a_truncated_mcap(run_dir, capsys):
    data = (run_dir / BUS_FILE).read_bytes()
    (run_dir / BUS_FILE).write_bytes(data[: len(data) // 2])
    _check_fails_naming(run_dir, capsys, str(run_dir / BUS_FILE))


def test_check_fails_on_garbage_in_the_mcap(run_dir, capsys):
    data = bytearray((run_dir / BUS_FILE).read_bytes())
    middle = len(data) // 2
    data[middle:middle + 4000] = bytes(range(256)) * 15 + bytes(160)
    (run_dir / BUS_FILE).write_bytes(bytes(data))
    out = _check_fails_naming(run_dir, capsys, str(run_dir / BUS_FILE))
    assert "Traceback" not in out


def test_start_seeks_to_the_episode_holding_that_time(run_dir):
    rows = read_frame_index(run_dir)
    first_of_1 = next(t for _, t, e in rows if e == 1)
    report = replay(run_dir, start_s=first_of_1 + 0.2, check=True)
    assert report.identical, report.text()
    assert report.skipped == sum(1 for *_, e in rows if e == 0) and report.frames == len(rows) - report.skipped


@pytest.mark.parametrize("args, error", [
    (["--speed", "0"], "must be > 0"), (["--speed", "-2"], "must be > 0"), (["--speed", "inf"], "must be finite"),
    (["--start", "-1"], "must be >= 0"),
])
def test_bad_speed_and_start_are_refused(run_dir, args, error, capsys):
    assert main(["replay", str(run_dir), *args]) == 2 and error in capsys.readouterr().err


def test_speed_and_fast_exclude_each_other(run_dir, capsys):
    assert main(["replay", str(run_dir), "--speed", "2", "--fast"]) == 2
    assert "--speed and --fast exclude each other" in capsys.readouterr().err


def test_a_start_past_the_end_is_refused(run_dir, capsys):
    assert main(["replay", str(run_dir), "--start", "999"]) == 2
    assert "--start 999 s is outside the recording" in capsys.readouterr().err

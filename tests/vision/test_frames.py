import cv2
import numpy as np
import pytest

from sharkswarm.vision.frames import FrameSourceError, ImageFolderSource, VideoSource, open_source


def write_video(path, n, size=(320, 240), fps=20.0):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    for k in range(n):
        writer.write(np.full((size[1], size[0], 3), 10 * k, np.uint8))
    writer.release()


def test_video_file_frames_have_index_and_timestamp(tmp_path):
    write_video(tmp_path / "v.avi", 5)
    with open_source(tmp_path / "v.avi") as source:
        frames = list(source)
    assert source.image_size == (320, 240)
    assert [f.index for f in frames] == [0, 1, 2, 3, 4]
    np.testing.assert_allclose([f.timestamp for f in frames], np.arange(5) / 20.0)
    assert frames[3].image.mean() == pytest.approx(30, abs=3)


def test_missing_and_corrupt_videos_are_errors(tmp_path):
    with pytest.raises(FrameSourceError, match="not found"):
        VideoSource(tmp_path / "nope.mp4")
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(np.random.default_rng(0).bytes(5000))
    with pytest.raises(FrameSourceError, match="bad.mp4"):
        VideoSource(bad)


def test_image_folder_in_name_order_and_size_checked(tmp_path):
    for name, value in (("b.png", 20), ("a.png", 10), ("c.png", 30)):
        cv2.imwrite(str(tmp_path / name), np.full((48, 64), value, np.uint8))
    source = open_source(str(tmp_path), fps=10.0)
    assert isinstance(source, ImageFolderSource) and source.image_size == (64, 48)
    frames = list(source)
    assert [int(f.image.mean()) for f in frames] == [10, 20, 30]
    np.testing.assert_allclose([f.timestamp for f in frames], [0.0, 0.1, 0.2])
    cv2.imwrite(str(tmp_path / "d.png"), np.zeros((10, 10), np.uint8))
    (tmp_path / "e.png").write_bytes(b"not a png")
    source = ImageFolderSource(tmp_path)
    with pytest.raises(FrameSourceError, match="d.png is 10x10"):
        list(source)


def test_empty_folder_is_an_error(tmp_path):
    with pytest.raises(FrameSourceError, match="no images"):
        ImageFolderSource(tmp_path)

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


def textured_video(path, n=60, size=(320, 240)):
    """Frames with detail (JPEG frames big enough that a cut or damaged byte range hits them)."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, size)
    for k in range(n):
        image = np.full((size[1], size[0], 3), 4 * k, np.uint8)
        cv2.putText(image, str(k), (50, 100), cv2.FONT_HERSHEY_SIMPLEX, 2, (255, 255, 255), 3)
        writer.write(image)
    writer.release()
    return path.read_bytes()


def test_a_truncated_video_is_an_error_naming_it(tmp_path):
    data = textured_video(tmp_path / "full.avi")
    (tmp_path / "cut.avi").write_bytes(data[: len(data) // 3])
    with VideoSource(tmp_path / "full.avi") as source:
        assert source.frame_count == 60 and len(list(source)) == 60
    with VideoSource(tmp_path / "cut.avi") as source, \
            pytest.raises(FrameSourceError, match=r"cut.avi: ended after \d+ of the 60 frames .*truncated"):
        list(source)


def test_a_frame_that_fails_to_decode_is_an_error_naming_it(tmp_path):
    data = bytearray(textured_video(tmp_path / "full.avi"))
    rng = np.random.default_rng(0)
    for i in range(len(data) // 4, len(data) - 2000, 997):  # damage bytes inside the later frames
        data[i] = rng.integers(0, 256)
    (tmp_path / "damaged.avi").write_bytes(bytes(data))
    with VideoSource(tmp_path / "damaged.avi") as source, \
            pytest.raises(FrameSourceError, match=r"damaged.avi: frame \d+ of 60 failed to decode"):
        list(source)

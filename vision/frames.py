"""Camera frames and the frame sources behind one interface.

A frame source has `read() -> Frame | None` (None at the end of a stream), `image_size`
(width, height) in px, and `close()`; it is also an iterator of frames and a context
manager. Sources: a live camera or stream (cv2.VideoCapture index or URL), a recorded
video file, a folder of images, and the mock camera (hil/camera.py, sharkswarm.hil).
Timestamps are capture times in seconds from the start of the stream.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


class FrameSourceError(RuntimeError):
    """A camera, video or image folder cannot be opened or read."""


@dataclass(frozen=True)
class Frame:
    """One camera image: its index in the stream, capture time (s) and pixels (BGR or gray)."""

    index: int
    timestamp: float
    image: np.ndarray

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in px."""
        return self.image.shape[1], self.image.shape[0]


class FrameSource:
    """Base of the frame sources: iteration and context management over `read()`."""

    image_size: tuple[int, int]

    def read(self) -> Frame | None:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __iter__(self):
        while (frame := self.read()) is not None:
            yield frame

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class VideoSource(FrameSource):
    """A video file, or a live camera (int index or URL) through cv2.VideoCapture.

    Files: the timestamp is index / fps of the container (index / 30 when it has none). A
    file that ends before the frame count its container states, or a frame that fails to
    decode, raises FrameSourceError naming the file and the frame (a truncated or corrupt
    recording must not pass for a short one).
    Live: the host's monotonic clock since the first frame.
    """

    def __init__(self, spec: str | int | Path, default_fps: float = 30.0):
        self.live = isinstance(spec, int) or "://" in str(spec)
        if not self.live and not Path(spec).is_file():
            raise FrameSourceError(f"video file not found: {spec}")
        self.spec = spec
        self._cap = cv2.VideoCapture(spec if isinstance(spec, int) else str(spec))
        if not self._cap.isOpened():
            raise FrameSourceError(f"cannot open video {spec!r} (not a video, corrupt, or no such camera)")
        fps = self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = fps if fps and np.isfinite(fps) and fps > 0 else default_fps
        count = 0 if self.live else self._cap.get(cv2.CAP_PROP_FRAME_COUNT)
        self.frame_count = int(count) if count and np.isfinite(count) and count > 0 else None  # the container's
        self._index = 0
        self._t0: float | None = None
        self._pending = self._grab()
        if self._pending is None:
            self._cap.release()
            raise FrameSourceError(f"video {spec!r} has no decodable frames (corrupt or empty)")
        self.image_size = self._pending.size

    def _grab(self) -> Frame | None:
        ok, image = self._cap.read()
        if not ok or image is None:
            if self.frame_count is not None and self._index < self.frame_count:
                self._fail()
            return None
        if self.live:
            now = time.monotonic()
            self._t0 = now if self._t0 is None else self._t0
            t = now - self._t0
        else:
            t = self._index / self.fps
        frame = Frame(self._index, t, image)
        self._index += 1
        return frame

    def _fail(self) -> None:
        """Raise for a file whose frame `self._index` (of `frame_count`) cannot be read."""
        i, n = self._index, self.frame_count
        rest = self._cap.read()[0]  # anything after it: a corrupt frame; nothing: the file ends early
        what = (f"frame {i} of {n} failed to decode (corrupt)" if rest else
                f"ended after {i} of the {n} frames its container states (truncated or corrupt)")
        raise FrameSourceError(f"video {self.spec}: {what}")

    def read(self) -> Frame | None:
        if self._pending is not None:
            frame, self._pending = self._pending, None
            return frame
        return self._grab()

    def close(self) -> None:
        self._cap.release()


class ImageFolderSource(FrameSource):
    """The images of a folder in name order; timestamp = index / fps."""

    def __init__(self, folder: str | Path, fps: float = 30.0):
        folder = Path(folder)
        if not folder.is_dir():
            raise FrameSourceError(f"image folder not found: {folder}")
        self.paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.paths:
            raise FrameSourceError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in {folder}")
        self.fps = fps
        self._index = 0
        first = self._load(self.paths[0])
        self.image_size = (first.shape[1], first.shape[0])

    @staticmethod
    def _load(path: Path) -> np.ndarray:
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise FrameSourceError(f"cannot decode image {path} (corrupt or not an image)")
        return image

    def read(self) -> Frame | None:
        if self._index >= len(self.paths):
            return None
        image = self._load(self.paths[self._index])
        if (image.shape[1], image.shape[0]) != self.image_size:
            raise FrameSourceError(f"image {self.paths[self._index]} is {image.shape[1]}x{image.shape[0]} px, "
                                   f"the folder's first image is {self.image_size[0]}x{self.image_size[1]}")
        frame = Frame(self._index, self._index / self.fps, image)
        self._index += 1
        return frame


def open_source(spec: str | int | Path, fps: float = 30.0) -> FrameSource:
    """A frame source for a camera index ("0" or 0), a URL, a video file or an image folder."""
    if isinstance(spec, str) and spec.isdigit():
        spec = int(spec)
    if not isinstance(spec, int) and Path(spec).is_dir():
        return ImageFolderSource(spec, fps)
    return VideoSource(spec)


def to_gray(image: np.ndarray) -> np.ndarray:
    """A grayscale view of a BGR, BGRA or gray image."""
    if image.ndim == 2:
        return image
    code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
    return cv2.cvtColor(image, code)

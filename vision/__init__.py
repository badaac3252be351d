"""sharkswarm.vision: camera frame sources, marker detection and the pose tracker.

Imports: the core only. Calibration builds on vision; vision names what it needs of a calibration as
the `PoolProjection` protocol and never imports it (tests/test_architecture.py).
"""

from .frames import Frame, FrameSource, FrameSourceError, ImageFolderSource, VideoSource, open_source
from .markers import MarkerConfig, MarkerDetector, MarkerSighting
from .tracker import COASTING, LOST, TRACKING, PoolProjection, Track, Tracker, TrackerConfig

__all__ = ["Frame", "FrameSource", "FrameSourceError", "ImageFolderSource", "VideoSource", "open_source",
           "MarkerConfig", "MarkerDetector", "MarkerSighting", "COASTING", "LOST", "TRACKING", "PoolProjection", "Track",
           "Tracker", "TrackerConfig"]

"""sharkswarm.vision: camera frame sources, the mock overhead camera, marker detection and the pose tracker.

Imports: sim and the core (calibration only for type hints: calibration builds on vision).
"""

from .frames import Frame, FrameSource, FrameSourceError, ImageFolderSource, VideoSource, open_source
from .markers import MarkerConfig, MarkerDetector, MarkerSighting
from .mock_camera import CameraRig, MockCamera, RobotPose, world_poses
from .tracker import COASTING, LOST, TRACKING, Track, Tracker, TrackerConfig

__all__ = ["Frame", "FrameSource", "FrameSourceError", "ImageFolderSource", "VideoSource", "open_source",
           "MarkerConfig", "MarkerDetector", "MarkerSighting", "CameraRig", "MockCamera", "RobotPose",
           "world_poses", "COASTING", "LOST", "TRACKING", "Track", "Tracker", "TrackerConfig"]

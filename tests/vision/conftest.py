"""Shared mock-camera fixtures: a 1920x1080 rig with a 6° tilt and its pool calibration."""

import numpy as np
import pytest

from sharkswarm.calibration import Intrinsics
from sharkswarm.calibration.pool import calibrate_pool
from sharkswarm.hil.camera import CameraRig, MockCamera, RobotPose


@pytest.fixture(scope="session")
def rig():
    return CameraRig(tilt_deg=6.0)


@pytest.fixture(scope="session")
def calibration(rig):
    still = MockCamera(lambda t: [], rig, noise_std=2.0, blur_sigma_px=0.7)
    return calibrate_pool([still.read() for _ in range(2)], intrinsics=Intrinsics(rig.K, rig.distortion))


def circling(robot_id, center, radius, speed, phase=0.0, clockwise=False):
    """Pose provider term: a robot on a circle at constant speed (heading tangent)."""
    def pose(t):
        s = -1.0 if clockwise else 1.0
        a = phase + s * speed / radius * t
        x, y = center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)
        return RobotPose(robot_id, x, y, float(np.angle(np.exp(1j * (a + s * np.pi / 2)))))
    return pose


@pytest.fixture(scope="session")
def circling_term():
    """`circling` for test modules (`from conftest import` finds another folder's conftest in a mixed run)."""
    return circling


@pytest.fixture
def circling_poses():
    """Three robots on circles; robot 1 starts heading ≈ π so its heading wraps across ±π."""
    terms = [circling(0, (-0.8, 0.5), 0.5, 0.25), circling(1, (0.9, 0.2), 0.4, 0.2, phase=np.pi / 2 - 0.05),
             circling(2, (0.0, -1.0), 0.6, 0.3, clockwise=True)]
    return lambda t: [term(t) for term in terms]

"""Turning a desired heading into a policy action: the shared steering law of the heuristics."""

from __future__ import annotations

import numpy as np

from .motion import ACTION_BOUND, wrap_angle

FULL_OFFSET_ERROR = 0.5  # rad of heading error that commands the full tail offset


def steer(heading: np.ndarray, desired_heading: np.ndarray, throttle: np.ndarray | float = 1.0) -> np.ndarray:
    """Action (..., 2) that turns towards desired_heading at the given throttle in [0, 1].

    The offset is proportional to the heading error, saturating at FULL_OFFSET_ERROR;
    throttle 1 is the full tail-beat frequency.
    """
    error = wrap_angle(desired_heading - heading)
    a_offset = ACTION_BOUND * np.clip(error / FULL_OFFSET_ERROR, -1.0, 1.0)
    a_omega = ACTION_BOUND * (2.0 * np.clip(throttle, 0.0, 1.0) - 1.0) * np.ones_like(error)
    return np.stack([a_omega, a_offset], axis=-1)

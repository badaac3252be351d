"""benchmarks/escape_analysis.py: the escape statistics of failed trials."""

import numpy as np
import pytest

from escape_analysis import escape_statistics  # benchmarks/escape_analysis.py


def test_an_evader_orbiting_with_both_pursuers_trailing_on_an_inner_circle():
    t = np.linspace(0.0, 2 * np.pi, 121)  # the evader's lap over the whole episode: half a lap in the last half
    ring = lambda radius, lag: radius * np.stack([np.cos(t - lag), np.sin(t - lag)], axis=-1)
    positions = np.stack([ring(1.2, 0.3), ring(1.2, 0.5), ring(1.7, 0.0)], axis=1)[:, None]  # (T+1, B=1, R=3, 2)
    stats = escape_statistics(np.repeat(positions, 2, axis=1), np.array([0, 1]), n_pursuers=2)
    assert stats["evader_from_centre_m"] == pytest.approx(1.7)
    assert stats["pursuers_from_centre_m"] == pytest.approx(1.2)
    assert stats["evader_laps"] == pytest.approx(0.5, abs=0.01)
    assert stats["pursuer_angle_deg"] < 30  # both on one side of it


def test_a_pincer_measures_180_degrees():
    evader = np.zeros((11, 1, 1, 2))
    pursuers = np.broadcast_to(np.array([[1.0, 0.0], [-0.5, 0.0]]), (11, 1, 2, 2))
    stats = escape_statistics(np.concatenate([pursuers, evader], axis=2), np.array([0]), n_pursuers=2)
    assert stats["pursuer_angle_deg"] == pytest.approx(180.0)
    assert stats["nearest_gap_m"] == pytest.approx(0.5)

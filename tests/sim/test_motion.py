"""Motion model: lags, saturation, turn-rate limit, walls, the action map and profile checks."""

import math

import numpy as np
import pytest

from sharkswarm.sim.motion import (MotionProfile, ProfileArrays, action_to_command, command_targets,
                                   command_to_action, integrate_substep, lag_decay, wrap_angle)


def run(profile, command, duration, h=0.05, pos=(0.0, 0.0), heading=0.0, half_size=2.0):
    prof = ProfileArrays.stack([profile])
    p = np.array([[pos]], dtype=float)
    th = np.array([[heading]], dtype=float)
    v = np.zeros((1, 1))
    r = np.zeros((1, 1))
    v_target, r_target = command_targets(np.array([[command]], dtype=float), prof)
    for _ in range(int(round(duration / h))):
        p, th, v, r, vel = integrate_substep(p, th, v, r, v_target, r_target, lag_decay(prof, h), prof, h,
                                             half_size)
    return p[0, 0], wrap_angle(th[0, 0]), v[0, 0], r[0, 0], vel[0, 0]


def test_speed_follows_a_first_order_lag():
    prof = MotionProfile()  # v* = min(0.12 * 1.0, 0.2) = 0.12 at 1 Hz
    for t in (0.25, 0.5, 1.5):
        _, _, v, _, _ = run(prof, (1.0, 0.0), t)
        assert v == pytest.approx(0.12 * (1 - math.exp(-t / prof.speed_tau)), rel=1e-12)


def test_speed_saturates_at_top_speed():
    _, _, v, _, _ = run(MotionProfile(), (2.0, 0.0), 10.0)  # k_v ω = 0.24 > 0.2
    assert v == pytest.approx(0.2, abs=1e-9)
    _, _, v, _, _ = run(MotionProfile(max_speed=0.3, speed_gain=0.18), (50.0, 0.0), 10.0)  # ω clipped to 2 Hz
    assert v == pytest.approx(0.3, abs=1e-9)


def test_yaw_rate_lag_and_turn_limit():
    prof = MotionProfile()  # r* = 1.6 * 0.25 = 0.4 rad/s
    _, _, _, r, _ = run(prof, (1.0, 0.25), 0.5)
    assert r == pytest.approx(0.4 * (1 - math.exp(-0.5 / prof.yaw_tau)), rel=1e-12)
    fast = MotionProfile(yaw_gain=10.0)  # r* = 5 rad/s → limited to 0.8
    _, th, _, r, _ = run(fast, (0.0, 0.5), 2.0)
    assert r == pytest.approx(0.8 * (1 - math.exp(-2.0 / fast.yaw_tau)), rel=1e-12)
    assert abs(th) <= 0.8 * 2.0 + 1e-12


def test_straight_swim_distance():
    prof = MotionProfile()
    p, th, _, _, _ = run(prof, (2.0, 0.0), 4.0, h=0.01)
    expected = 0.2 * (4.0 - prof.speed_tau * (1 - math.exp(-4.0 / prof.speed_tau)))
    assert th == 0.0 and p[1] == 0.0
    assert p[0] == pytest.approx(expected, rel=0.01)


def test_walls_hold_the_robot_inside_and_stop_its_normal_velocity():
    p, _, v, _, vel = run(MotionProfile(), (2.0, 0.0), 20.0, pos=(1.0, 0.3))
    assert p[0] == pytest.approx(2.0) and p[1] == pytest.approx(0.3)
    assert v > 0.19 and vel[0] == 0.0
    p, _, _, _, _ = run(MotionProfile(body_radius=0.1), (2.0, 0.0), 20.0, heading=-math.pi / 2)
    assert p[1] == pytest.approx(-1.9)


def test_action_map_is_affine_and_invertible():
    prof = MotionProfile()
    cmd = action_to_command(np.array([[-2.0, -2.0], [0.0, 0.0], [2.0, 1.0], [5.0, -9.0]]),
                            prof.max_frequency, prof.max_offset)
    np.testing.assert_allclose(cmd, [[0.0, -0.5], [1.0, 0.0], [2.0, 0.25], [2.0, -0.5]])
    a = np.array([[0.3, -1.2], [1.9, 0.4]])
    np.testing.assert_allclose(command_to_action(action_to_command(a, 2.0, 0.5), 2.0, 0.5), a)


def test_wrap_angle_range():
    wrapped = wrap_angle(np.array([np.pi, -np.pi, 3 * np.pi, -3 * np.pi + 1e-9, 0.1, 7.0]))
    assert np.all(wrapped > -np.pi) and np.all(wrapped <= np.pi)
    np.testing.assert_allclose(wrapped[:3], [np.pi, np.pi, np.pi])
    assert wrapped[5] == pytest.approx(7.0 - 2 * np.pi)


@pytest.mark.parametrize("field,value", [("max_speed", -0.1), ("speed_tau", 0.0), ("yaw_gain", float("nan")),
                                         ("body_radius", -1.0), ("max_speed", 40.0)])
def test_impossible_profiles_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        MotionProfile(**{field: value})


@pytest.mark.parametrize("field", ["max_speed", "speed_gain", "speed_tau", "max_frequency", "max_offset", "yaw_gain",
                                   "max_yaw_rate", "yaw_tau", "body_radius", "body_width", "speed_noise", "yaw_noise"])
@pytest.mark.parametrize("value", [-1.0, "0.1", float("nan")])
def test_a_bad_value_of_each_field_is_refused_naming_it(field, value):
    with pytest.raises(ValueError, match=f"^motion profile.{field}: "):
        MotionProfile(**{field: value})


def test_profile_from_toml(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("[profile]\nmax_speed = 0.25\nyaw_tau = 0.3\n")
    assert MotionProfile.from_toml(path) == MotionProfile(max_speed=0.25, yaw_tau=0.3)
    path.write_text("max_sped = 0.25\n")
    with pytest.raises(ValueError, match="max_sped"):
        MotionProfile.from_toml(path)
    with pytest.raises(FileNotFoundError, match="nothere"):
        MotionProfile.from_toml(tmp_path / "nothere.toml")

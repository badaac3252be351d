import numpy as np
import pytest

from sharkswarm.vision.frames import to_gray
from sharkswarm.vision.markers import MarkerConfig, MarkerDetector, marker_pose, square_corners
from sharkswarm.hil.camera import MockCamera, RobotPose


def test_square_corners_follow_opencv_order_and_pose_round_trips():
    corners = square_corners(np.array([1.0, 2.0]), np.pi / 2, 0.2)  # top edge towards +y
    np.testing.assert_allclose(corners, [[0.9, 2.1], [1.1, 2.1], [1.1, 1.9], [0.9, 1.9]])
    for angle in (-3.1, -1.0, 0.0, 2.0, np.pi):
        center, up = marker_pose(square_corners(np.array([0.3, -0.4]), angle, 0.12))
        np.testing.assert_allclose(center, [0.3, -0.4], atol=1e-12)
        assert abs(np.angle(np.exp(1j * (up - angle)))) < 1e-9


def test_reference_marker_corners_have_top_edge_towards_plus_y():
    c = MarkerConfig().reference_corners(41)
    np.testing.assert_allclose(c.mean(axis=0), [1.9, -1.9])
    assert c[0, 1] == c[1, 1] > c[2, 1] and c[1, 0] > c[0, 0]


def test_marker_map_rejects_reference_ids_as_robots():
    with pytest.raises(ValueError, match="40"):
        MarkerConfig(robot_of_marker={40: 0})


@pytest.mark.parametrize("field, value", [("robot_marker_side", 0.0), ("reference_marker_side", -0.15),
                                         ("robot_marker_side", "12 cm"), ("dictionary", 0.5),
                                         ("robot_of_marker", [0, 1]), ("yaw_offset", 0.0), ("reference_positions", None)])
def test_a_bad_marker_config_field_is_refused_naming_it(field, value):
    with pytest.raises(ValueError, match=f"^marker config.{field}: "):
        MarkerConfig(**{field: value})


@pytest.mark.parametrize("refinement", ["subpix", "contour"])
def test_detects_every_marker_of_a_mock_frame_at_its_true_place(rig, refinement):
    poses = [RobotPose(i, -1.2 + 0.8 * i, 0.4 * (-1) ** i, 0.9 * i - 2.0) for i in range(4)]
    image = to_gray(MockCamera(lambda t: poses, rig, noise_std=3.0, blur_sigma_px=0.8).read().image)
    sightings = {s.marker_id: s for s in MarkerDetector(corner_refinement=refinement).detect(image)}
    assert set(sightings) == {0, 1, 2, 3, 40, 41, 42, 43}
    for p in poses:
        truth = rig.pool_to_image(square_corners(np.array([p.x, p.y]), p.heading, 0.12))
        assert np.linalg.norm(sightings[p.robot_id].corners.mean(0) - truth.mean(0)) < 0.3  # px


def test_region_search_finds_only_markers_inside_regions(rig):
    poses = [RobotPose(0, -1.0, 0.0, 0.0), RobotPose(1, 1.0, 0.0, 0.0)]
    image = to_gray(MockCamera(lambda t: poses, rig).read().image)
    u, v = rig.pool_to_image(np.array([[-1.0, 0.0]]))[0].astype(int)
    found = MarkerDetector().detect_regions(image, [(u - 40, v - 40, u + 40, v + 40), (u - 30, v - 30, u + 50, v + 50)])
    assert [s.marker_id for s in found] == [0]

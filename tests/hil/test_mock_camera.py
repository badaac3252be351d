import numpy as np
import pytest

from sharkswarm.hil.camera import CameraRig, MockCamera, RobotPose
from sharkswarm.sim.world import PoolWorld, WorldConfig
from sharkswarm.vision.frames import to_gray
from sharkswarm.vision.markers import MarkerDetector, square_corners


@pytest.fixture(scope="module")
def rig():
    return CameraRig(tilt_deg=6.0)


def test_frames_carry_index_timestamp_and_size(rig):
    cam = MockCamera(lambda t: [RobotPose(0, 0.0, 0.0, 0.0)], rig, fps=25.0, color=True)
    frames = [cam.read() for _ in range(3)]
    assert [f.index for f in frames] == [0, 1, 2]
    np.testing.assert_allclose([f.timestamp for f in frames], [0.0, 0.04, 0.08])
    assert frames[0].image.shape == (1080, 1920, 3) and frames[0].size == (1920, 1080)


def test_renders_a_pool_world_robots_at_their_poses(rig):
    world = PoolWorld(WorldConfig(n_pursuers=2), batch_size=1)
    world.reset(seeds=[4])
    image = to_gray(MockCamera(world, rig, color=False).read().image)
    found = {s.marker_id: s for s in MarkerDetector().detect(image)}
    for i in range(3):
        truth = rig.pool_to_image(square_corners(world.state.pos[0, i], world.state.heading[0, i], 0.12))
        assert np.linalg.norm(found[i].corners - truth, axis=1).max() < 1.0  # px


def test_glare_hides_markers():
    cam = MockCamera(lambda t: [RobotPose(i, -1.0 + i, 0.5, 0.3) for i in range(3)], CameraRig(), glare_probability=1.0)
    ids = {s.marker_id for s in MarkerDetector().detect(to_gray(cam.read().image))}
    assert cam.last_glared == [0, 1, 2]
    assert ids == {40, 41, 42, 43}


def test_lens_distortion_moves_markers_where_the_rig_projects_them():
    rig = CameraRig(image_size=(1920, 1080), dist_coeffs=(-0.12, 0.03, 0.0, 0.0, 0.0))
    pose = RobotPose(0, 1.6, 1.5, 0.4)
    image = MockCamera(lambda t: [pose], rig, color=False).read().image
    found = {s.marker_id: s for s in MarkerDetector().detect(image)}
    truth = rig.pool_to_image(square_corners(np.array([pose.x, pose.y]), pose.heading, 0.12))
    undistorted = CameraRig(image_size=(1920, 1080)).pool_to_image(np.array([[pose.x, pose.y]]))
    assert np.linalg.norm(found[0].corners.mean(0) - truth.mean(0)) < 0.5
    assert np.linalg.norm(truth.mean(0) - undistorted[0]) > 5  # the distortion is not negligible there


def test_noise_is_seeded():
    def render(seed):
        return MockCamera(lambda t: [], CameraRig(image_size=(1920, 1080)), noise_std=5.0, seed=seed).read().image
    assert np.array_equal(render(1), render(1)) and not np.array_equal(render(1), render(2))


def test_tail_beat_swings_the_heads_and_last_poses_hold_the_truth():
    from sharkswarm.hil.camera import TailBeat
    beat = TailBeat(20.0, 2.0)
    cam = MockCamera(lambda t: [RobotPose(0, 0.0, 0.0, 0.5), RobotPose(1, 1.0, 0.5, -0.5)], CameraRig(),
                     tail_beat=beat, color=False)
    swings = []
    for _ in range(8):  # 8 frames at 30 fps: half a 2 Hz beat
        frame = cam.read()
        found = {s.marker_id: s for s in MarkerDetector().detect(frame.image)}
        for pose in cam.last_poses:
            truth = CameraRig().pool_to_image(square_corners(np.array([pose.x, pose.y]), pose.heading, 0.12))
            assert np.linalg.norm(found[pose.robot_id].corners - truth, axis=1).max() < 1.0  # drawn swung
        swings.append([np.degrees(p.heading - h) for p, h in zip(cam.last_poses, (0.5, -0.5))])
        assert cam.last_poses[0].heading == pytest.approx(0.5 + beat.yaw(0, frame.timestamp))
    swings = np.array(swings)
    assert np.abs(swings).max() <= 20.0 + 1e-9 and np.ptp(swings[:, 0]) > 30  # ±20°, most of it reached
    assert not np.allclose(swings[:, 0], swings[:, 1])  # robots do not swing in step


def test_gain_darkens_the_image():
    bright = MockCamera(lambda t: [], CameraRig(image_size=(320, 180)), color=False).read().image
    dark = MockCamera(lambda t: [], CameraRig(image_size=(320, 180)), color=False, gain=0.45).read().image
    assert dark.mean() == pytest.approx(0.45 * bright.mean(), rel=0.02)

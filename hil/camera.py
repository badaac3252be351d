"""The mock overhead camera: renders the simulated pool as the real camera would see it.

A `CameraRig` is the pinhole camera above the pool (intrinsics, optional lens
distortion, tilt); `MockCamera` is a frame source that draws, each `read()`, the pool
floor with its reference markers and every robot's body with its marker, then applies
a lighting gradient, glare that hides markers, blur, sensor noise and lens distortion.
Robot poses come from any provider: a `PoolWorld` (environment 0) or a callable
`poses(t) -> iterable of RobotPose` evaluated at the frame's capture time t (s).
A `TailBeat` swings each body's (and so its marker's, the head's) yaw about the
provider's heading, as a robot shark's head swings with every tail beat; `last_poses`
holds the poses drawn in the latest frame (the truth for a tracker).
Markers are rendered supersampled so that their image corners are exact to ~0.05 px.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable, NamedTuple

import cv2
import numpy as np

from sharkswarm.calibration import Calibration, Intrinsics, PoolMapping
from sharkswarm.vision.frames import Frame, FrameSource
from sharkswarm.vision.markers import MarkerConfig, square_corners

SUPERSAMPLE = 4
QUIET_ZONE_CELLS = 1  # white border around a marker, in marker cells


class RobotPose(NamedTuple):
    """A robot's pose in the pool frame: id, position (m), heading (rad)."""

    robot_id: int
    x: float
    y: float
    heading: float


def world_poses(world, env: int = 0) -> list[RobotPose]:
    """Current poses of environment `env` of a sim PoolWorld (robot ids 0 … R−1)."""
    s = world.state
    return [RobotPose(i, float(s.pos[env, i, 0]), float(s.pos[env, i, 1]), float(s.heading[env, i]))
            for i in range(s.pos.shape[1])]


@dataclass(frozen=True)
class CameraRig:
    """A pinhole camera looking down at the pool centre from `distance_m`.

    tilt_deg: rotation of the camera about its x axis away from straight down;
    roll_deg: about its optical axis. camera_matrix None: the focal length is chosen so
    that the pool plus `margin_m` just fits the image. dist_coeffs: OpenCV's (k1, k2, p1, p2, k3).
    A robot's centre may be at a wall, so its marker reaches up to 0.085 m past it (turned
    45°) and its quiet zone 0.113 m: with the default 0.1 m the quiet zone of a robot at
    the walls along the image's long edges is cut off by the image edge (MarkerDetector
    pads the image for that); margin_m below 0.09 m cuts off markers.
    """

    image_size: tuple[int, int] = (1920, 1080)
    distance_m: float = 3.0
    tilt_deg: float = 0.0
    roll_deg: float = 0.0
    half_size: float = 2.0
    margin_m: float = 0.1
    camera_matrix: np.ndarray | None = None
    dist_coeffs: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def rotation(self) -> np.ndarray:
        """World (pool) → camera rotation."""
        down = np.diag([1.0, -1.0, -1.0])  # camera x = pool x, camera y = −pool y, looking down
        t, r = np.radians(self.tilt_deg), np.radians(self.roll_deg)
        tilt = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
        roll = np.array([[np.cos(r), -np.sin(r), 0], [np.sin(r), np.cos(r), 0], [0, 0, 1]])
        return roll @ tilt @ down

    @property
    def translation(self) -> np.ndarray:
        return np.array([0.0, 0.0, self.distance_m])

    @property
    def K(self) -> np.ndarray:
        if self.camera_matrix is not None:
            return np.asarray(self.camera_matrix, dtype=np.float64)
        w, h = self.image_size
        e = self.half_size + self.margin_m
        corners = np.array([[sx * e, sy * e, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
        cam = corners @ self.rotation.T + self.translation
        f = min(np.min((w / 2) / np.abs(cam[:, 0] / cam[:, 2])), np.min((h / 2) / np.abs(cam[:, 1] / cam[:, 2])))
        return np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])

    @property
    def distortion(self) -> np.ndarray:
        return np.asarray(self.dist_coeffs, dtype=np.float64)

    def homography(self) -> np.ndarray:
        """Pool plane (x, y, 1) → undistorted image pixel."""
        r, t = self.rotation, self.translation
        return self.K @ np.column_stack([r[:, 0], r[:, 1], t])

    def plane_homography(self, rvec, tvec) -> np.ndarray:
        """A plane at pose (rvec, tvec) in camera coordinates (its z = 0) → undistorted pixel."""
        r = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))[0]
        return self.K @ np.column_stack([r[:, 0], r[:, 1], np.asarray(tvec, dtype=np.float64).ravel()])

    def pool_to_image(self, points: np.ndarray) -> np.ndarray:
        """Image pixels (N, 2) of pool points (N, 2), lens distortion included."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        world = np.column_stack([p, np.zeros(len(p))])
        rvec = cv2.Rodrigues(self.rotation)[0]
        img, _ = cv2.projectPoints(world, rvec, self.translation, self.K, self.distortion)
        return img.reshape(-1, 2)

    def distortion_maps(self) -> tuple[np.ndarray, np.ndarray] | None:
        """remap() maps from the ideal (undistorted) render to the distorted image; None without distortion."""
        if not np.any(self.distortion):
            return None
        w, h = self.image_size
        grid = np.stack(np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32)), -1)
        ideal = cv2.undistortPoints(grid.reshape(-1, 1, 2), self.K, self.distortion, P=self.K)
        ideal = ideal.reshape(h, w, 2)
        return ideal[..., 0].copy(), ideal[..., 1].copy()


def marker_texture(dictionary: int, marker_id: int, cell_px: int = 16) -> np.ndarray:
    """The marker image with its white quiet zone, (6 + 2·quiet) cells square."""
    aruco = cv2.aruco.getPredefinedDictionary(dictionary)
    size = aruco.markerSize + 2
    img = cv2.aruco.generateImageMarker(aruco, marker_id, size * cell_px, borderBits=1)
    q = QUIET_ZONE_CELLS * cell_px
    return cv2.copyMakeBorder(img, q, q, q, q, cv2.BORDER_CONSTANT, value=255)


def paste_plane(canvas: np.ndarray, texture: np.ndarray, texture_to_image: np.ndarray,
                supersample: int = SUPERSAMPLE) -> None:
    """Draw a flat texture into `canvas` (gray uint8) in place through a homography, antialiased.

    Only the bounding box of the texture's image is rendered, `supersample`× finer and
    area-averaged, then alpha-blended; pixel centres are at integer coordinates.
    """
    th, tw = texture.shape[:2]
    quad = cv2.perspectiveTransform(np.array([[[0, 0], [tw, 0], [tw, th], [0, th]]], np.float64) - 0.5,
                                    texture_to_image)[0]
    h, w = canvas.shape[:2]
    x0, y0 = np.maximum(np.floor(quad.min(axis=0)).astype(int) - 1, 0)
    x1, y1 = np.minimum(np.ceil(quad.max(axis=0)).astype(int) + 2, [w, h])
    if x1 <= x0 or y1 <= y0:
        return
    s = supersample
    # high-res pixel (i, j) has its centre at canvas coordinates ((i + 0.5)/s − 0.5 + x0, …)
    to_hi = np.array([[s, 0, s * (0.5 - x0) - 0.5], [0, s, s * (0.5 - y0) - 0.5], [0, 0, 1.0]])
    m = to_hi @ texture_to_image
    size = ((x1 - x0) * s, (y1 - y0) * s)
    hi = cv2.warpPerspective(texture, m, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    alpha = cv2.warpPerspective(np.full_like(texture, 255), m, size, flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_CONSTANT)
    lo = cv2.resize(hi, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA).astype(np.float32)
    a = cv2.resize(alpha, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
    roi = canvas[y0:y1, x0:x1].astype(np.float32)
    canvas[y0:y1, x0:x1] = np.clip(roi * (1 - a) + lo * a + 0.5, 0, 255).astype(np.uint8)


def marker_homography(texture: np.ndarray, pool_corners: np.ndarray, pool_to_image: np.ndarray) -> np.ndarray:
    """Texture pixel → image pixel for a marker texture (quiet zone included) whose marker
    (black square) has the given pool-frame corners (4, 2)."""
    th = texture.shape[0]
    q = th * QUIET_ZONE_CELLS / (6 + 2 * QUIET_ZONE_CELLS)
    src = np.array([[q, q], [th - q, q], [th - q, th - q], [q, th - q]], dtype=np.float64) - 0.5
    tex_to_pool = cv2.getPerspectiveTransform(src.astype(np.float32), pool_corners.astype(np.float32))
    return pool_to_image @ tex_to_pool


@dataclass(frozen=True)
class TailBeat:
    """Head yaw swing: amplitude_deg · sin(2π · frequency_hz · t + phase), the phase per robot id.

    The phase of robot i is 2π · frac(0.618… · (i + 1)), so robots do not swing in step.
    """

    amplitude_deg: float = 20.0
    frequency_hz: float = 2.0  # the pursuer profile's max_frequency (sim/motion.py)

    def yaw(self, robot_id: int, t: float) -> float:
        """The swing (rad) added to robot `robot_id`'s heading at time t (s)."""
        phase = 2 * np.pi * ((0.6180339887 * (robot_id + 1)) % 1.0)
        return float(np.radians(self.amplitude_deg) * np.sin(2 * np.pi * self.frequency_hz * t + phase))

    def apply(self, poses: Iterable[RobotPose], t: float) -> list[RobotPose]:
        """`poses` with each heading swung (wrapped to (−π, π])."""
        return [p._replace(heading=float(np.angle(np.exp(1j * (p.heading + self.yaw(p.robot_id, t))))))
                for p in poses]


@dataclass
class MockCamera(FrameSource):
    """A frame source rendering robots from a pose provider; see the module docstring.

    glare_probability: chance per robot per frame that a glare spot covers its marker
    (`last_glared` lists those robots for the latest frame). noise_std: sensor noise (DN).
    blur_sigma_px: Gaussian optical blur. lighting_gradient: relative brightness change
    across the image (0.3: from 85 % to 115 %). gain: overall brightness factor (0.45: a
    dark pool). tail_beat: the head yaw swing (None: the provider's headings as they are).
    """

    poses: object  # PoolWorld or Callable[[float], Iterable[RobotPose]]
    rig: CameraRig = field(default_factory=CameraRig)
    markers: MarkerConfig = field(default_factory=MarkerConfig)
    fps: float = 30.0
    noise_std: float = 0.0
    blur_sigma_px: float = 0.0
    lighting_gradient: float = 0.0
    glare_probability: float = 0.0
    color: bool = True
    seed: int = 0
    body_length_m: float = 0.45
    body_width_m: float = 0.2
    clock: Callable[[], float] | None = None  # capture time source; default index / fps
    gain: float = 1.0
    tail_beat: TailBeat | None = None

    def __post_init__(self) -> None:
        self.image_size = self.rig.image_size
        self._rng = np.random.default_rng(self.seed)
        self._index = 0
        self._h = self.rig.homography()
        self._maps = self.rig.distortion_maps()
        self._textures: dict[int, np.ndarray] = {}
        self._base = self._render_floor()
        self._gain = self._lighting()
        self.last_glared: list[int] = []
        self.last_poses: list[RobotPose] = []
        if callable(self.poses):
            self._provider = self.poses
        elif hasattr(self.poses, "state"):
            self._provider = lambda t: world_poses(self.poses)
        else:
            raise TypeError("poses must be a PoolWorld or a callable t -> iterable of RobotPose")

    def _texture(self, marker_id: int) -> np.ndarray:
        if marker_id not in self._textures:
            self._textures[marker_id] = marker_texture(self.markers.dictionary, marker_id)
        return self._textures[marker_id]

    def _render_floor(self) -> np.ndarray:
        w, h = self.image_size
        canvas = np.full((h, w), 40, np.uint8)  # pool surround
        e = self.rig.half_size
        pool = cv2.perspectiveTransform(np.array([[[-e, -e], [e, -e], [e, e], [-e, e]]], np.float64), self._h)[0]
        cv2.fillPoly(canvas, [np.round(pool * 16).astype(np.int32)], 150, cv2.LINE_AA, shift=4)
        for marker_id in self.markers.reference_positions:
            tex = self._texture(marker_id)
            paste_plane(canvas, tex, marker_homography(tex, self.markers.reference_corners(marker_id), self._h))
        return canvas

    def _lighting(self) -> np.ndarray | None:
        if self.lighting_gradient == 0 and self.gain == 1:
            return None
        w, h = self.image_size
        x = np.linspace(-0.5, 0.5, w, dtype=np.float32)[None, :]
        y = np.linspace(-0.5, 0.5, h, dtype=np.float32)[:, None]
        return self.gain * (1.0 + self.lighting_gradient * (0.7 * x + 0.3 * y) * np.ones((h, 1), np.float32))

    def render(self, poses: Iterable[RobotPose]) -> np.ndarray:
        """One image of robots at `poses` (gray, or BGR when `color`)."""
        img = self._base.copy()
        self.last_glared = []
        side = self.markers.robot_marker_side
        t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
        body = np.column_stack([self.body_length_m / 2 * np.cos(t), self.body_width_m / 2 * np.sin(t)])
        poses = list(poses)
        # Every body first, then the markers: the sim lets robots pass through each other, and
        # a marker on a robot's back is above any body at the water line (drawn in pose order,
        # a pursuer's body hid a teammate's marker whenever they overlapped).
        for pose in poses:
            c, s = np.cos(pose.heading), np.sin(pose.heading)
            outline = body @ np.array([[c, s], [-s, c]]) + [pose.x, pose.y]
            px = cv2.perspectiveTransform(outline[None], self._h)[0]
            cv2.fillPoly(img, [np.round(px * 16).astype(np.int32)], 70, cv2.LINE_AA, shift=4)
        for pose in poses:
            marker_id = self.markers.marker_of_robot(pose.robot_id)
            up = pose.heading - self.markers.yaw_offset.get(pose.robot_id, 0.0)
            corners = square_corners(np.array([pose.x, pose.y]), up, side)
            tex = self._texture(marker_id)
            paste_plane(img, tex, marker_homography(tex, corners, self._h))
            if self.glare_probability > 0 and self._rng.random() < self.glare_probability:
                self._draw_glare(img, np.array([pose.x, pose.y]), side)
                self.last_glared.append(pose.robot_id)
        if self._gain is not None:
            img = cv2.multiply(img, self._gain, dtype=cv2.CV_8U)
        if self.blur_sigma_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), self.blur_sigma_px)
        if self.noise_std > 0:
            noise = self._rng.normal(0.0, self.noise_std, img.shape).astype(np.float32)
            img = cv2.add(img, noise, dtype=cv2.CV_8U)
        if self._maps is not None:
            img = cv2.remap(img, self._maps[0], self._maps[1], cv2.INTER_LINEAR, borderValue=40)
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if self.color else img

    def _draw_glare(self, img: np.ndarray, center: np.ndarray, side: float) -> None:
        """A saturated specular spot over most of a marker."""
        offset = (self._rng.random(2) - 0.5) * 0.3 * side
        pts = np.array([[center + offset, center + offset + [0.6 * side, 0]]])
        spot, edge = cv2.perspectiveTransform(pts, self._h)[0]
        radius = np.linalg.norm(edge - spot)
        cv2.circle(img, tuple(int(v) for v in np.round(spot)), int(round(radius)), 255, -1, cv2.LINE_AA)

    def read(self) -> Frame:
        t = self.clock() if self.clock is not None else self._index / self.fps
        poses = list(self._provider(t))
        self.last_poses = poses if self.tail_beat is None else self.tail_beat.apply(poses, t)
        frame = Frame(self._index, t, self.render(self.last_poses))
        self._index += 1
        return frame


def true_calibration(rig: CameraRig) -> Calibration:
    """The rig's exact calibration (its pinhole model, no estimation error): what the mock pool's tracker uses."""
    return Calibration(rig.image_size, Intrinsics(rig.K, rig.distortion), PoolMapping(np.linalg.inv(rig.homography())))

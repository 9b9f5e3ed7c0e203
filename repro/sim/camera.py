"""Wrist camera model: Intel RealSense D435i colour stream intrinsics, projection and a fast camera observable.

The paper (Supplementary Material, "Data collection") records 640 x 480 RGB frames from a wrist-mounted Intel
RealSense D435i. MuJoCo renders an ideal pinhole camera with square pixels and the principal point at the image
centre, parameterised by its vertical field of view, so the D435i colour stream is modelled by one number,
fy = 615 px at 480 px image height (see docs/simulation.md for where the numbers come from).
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
from dm_control import mjcf
from dm_control.composer.observation import observable
from dm_control.mujoco import engine


@dataclasses.dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixel-index coordinates (the centre of pixel (0, 0) is at u = v = 0)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def fovy_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.height / (2.0 * self.fy)))

    @property
    def fovx_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.width / (2.0 * self.fx)))

    def at_size(self, width: int, height: int) -> CameraIntrinsics:
        """The intrinsics MuJoCo uses when this camera (fixed vertical FOV) renders `width` x `height`."""
        return pinhole_from_fovy(self.fovy_deg, width, height)


def pinhole_from_fovy(fovy_deg: float, width: int, height: int) -> CameraIntrinsics:
    """MuJoCo's camera model: square pixels, principal point at the image centre, focal set by fovy."""
    f = height / (2.0 * math.tan(math.radians(fovy_deg) / 2.0))
    return CameraIntrinsics(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)


# Intel RealSense D435i colour stream at 640 x 480: vertical FOV 42.6 deg (datasheet RGB FOV 69 x 42 deg at
# 16:9; the 4:3 mode crops the sides), factory calibrations report fx ~ fy ~ 615 px at this size.
D435I_COLOR = pinhole_from_fovy(math.degrees(2.0 * math.atan(480 / (2.0 * 615.0))), 640, 480)


# Optical softness of the D435i colour stream (lens, demosaicing), as a Gaussian blur; it also removes the jaggies
# of rendering without multisampling (4x multisampling costs 2.5x the CPU render time). In pixels at 640 px width.
LENS_BLUR_SIGMA_PX_AT_640 = 0.6


def lens_blur(image: np.ndarray, random_state: np.random.RandomState | None = None) -> np.ndarray:
    """Observable corruptor: the lens blur, scaled with the image width (deterministic; no noise drawn)."""
    sigma = LENS_BLUR_SIGMA_PX_AT_640 * image.shape[1] / 640.0
    return cv2.GaussianBlur(image, (0, 0), sigma).reshape(image.shape)


def project_points(
    physics: mjcf.Physics,
    camera: mjcf.Element,
    points_world: np.ndarray,
    width: int,
    height: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Projects world points into a MuJoCo camera's image at the current physics state.

    Returns (uv_px, depth_m): (N, 2) pixel-index coordinates (u right, v down) and (N,) distances along the
    optical axis; points behind the camera have depth <= 0 and meaningless uv.
    """
    points = np.atleast_2d(np.asarray(points_world, dtype=np.float64))
    bound = physics.bind(camera)
    axes = np.asarray(bound.xmat).reshape(3, 3)  # columns: camera x (right), y (up), z (backwards)
    local = (points - bound.xpos) @ axes
    depth = -local[:, 2]
    intr = pinhole_from_fovy(float(bound.fovy), width, height)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intr.cx + intr.fx * local[:, 0] / depth
        v = intr.cy - intr.fy * local[:, 1] / depth
    return np.stack([u, v], axis=1), depth


class PersistentMJCFCamera(observable.MJCFCamera):
    """`MJCFCamera` that keeps one MuJoCo `Camera` (scene and buffers) alive instead of building it per frame.

    `Physics.render` allocates a new scene for every call (measured: 42 vs 27 ms per 640 x 480 frame with MuJoCo's
    default settings on the CPU renderer); the recorder renders thousands of frames from the same cameras.
    """

    def _callable(self, physics):
        camera = engine.Camera(
            physics, height=self.height, width=self.width, camera_id=self._mjcf_element.full_identifier
        )

        def get_observation():
            pixels = camera.render(
                depth=self.depth,
                segmentation=self.segmentation,
                scene_option=self.scene_option,
                render_flag_overrides=self.render_flag_overrides,
            )
            # `Camera.render` returns a flipped view of its reused buffer: copy, or the next frame overwrites it.
            return np.atleast_3d(pixels).copy()

        return get_observation


def look_at_xyaxes(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """MJCF `xyaxes` of a camera at `eye` looking at `target` with `up` as close to image-up as possible."""
    forward = np.asarray(target, dtype=np.float64) - np.asarray(eye, dtype=np.float64)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(up, dtype=np.float64))
    right /= np.linalg.norm(right)
    image_up = np.cross(right, forward)
    return np.concatenate([right, image_up])

"""Franka Emika Panda with a wrist-mounted RealSense D435i, as a composer entity.

The arm comes from MuJoCo Menagerie through the `mujoco_menagerie` package (never a hard-coded path;
`repro.menagerie`); this entity
adds the camera mount to the hand and declares the recorded observables (arm joint positions, wrist image).
"""

from __future__ import annotations

import mujoco
import numpy as np
from dm_control import composer, mjcf
from dm_control.composer import define
from dm_control.composer.observation import observable

from repro.menagerie import (  # noqa: F401 - MENAGERIE_ROBOT and MenagerieModelError: imported from here too
    ARM_JOINT_NAMES,
    MENAGERIE_ROBOT,
    MenagerieModelError,
    panda_model_path,
)
from repro.sim.camera import D435I_COLOR, CameraIntrinsics, PersistentMJCFCamera, lens_blur

FINGER_JOINT_NAMES = ("finger_joint1", "finger_joint2")
FINGER_OPEN_M = 0.04

# D435 housing: 90 x 25 x 25 mm. It sits on the +x face of the hand (hand half-depth 32 mm), its long side along
# the finger travel, lens level with the finger roots, looking along the gripper axis (hand +z), like common
# printed wrist mounts. The optical centre is 48 mm off the gripper axis, so the fingertips stay out of view.
CAMERA_HOUSING_HALF_SIZE_M = (0.0125, 0.045, 0.0125)
CAMERA_MOUNT_POS_M = (0.048, 0.0, 0.040)  # housing centre in the hand frame
# Camera axes in the hand frame: image right = hand +y, image up = hand +x (away from the gripper axis), so the
# camera looks along hand +z (MuJoCo cameras look along their -z).
CAMERA_XYAXES = (0.0, 1.0, 0.0, 1.0, 0.0, 0.0)


def panda_mjcf() -> mjcf.RootElement:
    """The Menagerie Panda (arm + hand) as an MJCF tree."""
    return mjcf.from_path(str(panda_model_path()))


class Panda(composer.Robot):
    """Panda arm and hand with a D435i colour camera on the hand; fingers held open."""

    def _build(self, name: str = "panda", intrinsics: CameraIntrinsics = D435I_COLOR) -> None:
        self._mjcf_root = panda_mjcf()
        self._mjcf_root.model = name
        # The Menagerie file brings its own light and a keyframe sized for the arm alone; lighting belongs to the
        # arena, and a keyframe would not match the composed model's qpos.
        for element in self._mjcf_root.find_all("light") + self._mjcf_root.find_all("key"):
            element.remove()
        self._joints = tuple(self._mjcf_root.find("joint", n) for n in ARM_JOINT_NAMES)
        self._finger_joints = tuple(self._mjcf_root.find("joint", n) for n in FINGER_JOINT_NAMES)
        mount = self._mjcf_root.find("body", "hand").add("body", name="camera_mount", pos=CAMERA_MOUNT_POS_M)
        mount.add(
            "geom",
            name="d435i_housing",
            type="box",
            size=CAMERA_HOUSING_HALF_SIZE_M,
            rgba=(0.12, 0.12, 0.13, 1.0),
            contype=0,
            conaffinity=0,
            group=2,
        )
        lens_pos = (0.0, 0.0, CAMERA_HOUSING_HALF_SIZE_M[2] + 0.001)
        self._wrist_camera = mount.add(
            "camera", name="wrist_camera", pos=lens_pos, xyaxes=CAMERA_XYAXES, fovy=intrinsics.fovy_deg
        )
        # IK target frame, coincident with the camera frame.
        self._wrist_camera_site = mount.add(
            "site", name="wrist_camera_site", pos=lens_pos, xyaxes=CAMERA_XYAXES, size=(0.005,), group=5
        )
        self._intrinsics = intrinsics

    def _build_observables(self) -> PandaObservables:
        return PandaObservables(self)

    @property
    def mjcf_model(self) -> mjcf.RootElement:
        return self._mjcf_root

    @property
    def actuators(self):
        return tuple(self._mjcf_root.find_all("actuator"))

    @property
    def joints(self) -> tuple[mjcf.Element, ...]:
        """The 7 arm joints, joint1..joint7 (what the dataset records; fingers excluded)."""
        return self._joints

    @property
    def wrist_camera(self) -> mjcf.Element:
        return self._wrist_camera

    @property
    def wrist_camera_site(self) -> mjcf.Element:
        return self._wrist_camera_site

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self._intrinsics

    def joint_limits(self, physics: mjcf.Physics) -> np.ndarray:
        """(7, 2) lower and upper limits of the arm joints in radians, read from the compiled model."""
        return np.array(physics.bind(self._joints).range, dtype=np.float64)

    def set_camera_mount_rotation(
        self, physics: mjcf.Physics, rotation_deg: tuple[float, float, float]
    ) -> None:
        """Re-seats the camera in its mount: rotates the lens by the rotation vector `rotation_deg` (mount axes).

        The IK target site keeps the nominal pose: the waypoints were taught with the camera as first mounted, so a
        camera that sits a little differently sees the visited ball a little off centre, as on the real arm.
        """
        x = np.asarray(CAMERA_XYAXES[:3], dtype=np.float64)
        y = np.asarray(CAMERA_XYAXES[3:], dtype=np.float64)
        nominal = np.stack([x, y, np.cross(x, y)], axis=1)
        rotvec = np.deg2rad(np.asarray(rotation_deg, dtype=np.float64))
        quat = np.empty(4)
        rotation = np.empty(9)
        angle = float(np.linalg.norm(rotvec))
        if angle > 0:
            mujoco.mju_axisAngle2Quat(quat, rotvec / angle, angle)
        else:
            quat[:] = (1.0, 0.0, 0.0, 0.0)
        mujoco.mju_quat2Mat(rotation, quat)
        mujoco.mju_mat2Quat(quat, (rotation.reshape(3, 3) @ nominal).ravel())
        physics.bind(self._wrist_camera).quat = quat

    def set_arm_qpos(self, physics: mjcf.Physics, qpos: np.ndarray) -> None:
        """Places the arm kinematically (the recorded data needs poses, not dynamics); fingers stay open."""
        physics.bind(self._joints).qpos = qpos
        physics.bind(self._finger_joints).qpos = FINGER_OPEN_M


class PandaObservables(composer.Observables):
    """What the real recorder logged at every step: the 7 arm joint positions and the wrist RGB frame."""

    @define.observable
    def joint_positions(self):
        return observable.MJCFFeature("qpos", self._entity.joints)

    @define.observable
    def wrist_camera(self):
        intr = self._entity.intrinsics
        # The wrist camera only ever sees the table, so the skybox (a full-screen pass) is not drawn.
        return PersistentMJCFCamera(
            self._entity.wrist_camera,
            height=intr.height,
            width=intr.width,
            render_flag_overrides={"skybox": False},
            corruptor=lens_blur,
        )

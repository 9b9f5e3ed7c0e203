"""Inverse kinematics for camera poses: dm_control's damped least squares plus joint-limit and residual checks."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Sequence

import mujoco
import numpy as np
from dm_control import mjcf
from dm_control.utils import inverse_kinematics

POS_TOLERANCE_M = 1e-3
ROT_TOLERANCE_RAD = np.deg2rad(0.5)
JOINT_LIMIT_MARGIN_RAD = np.deg2rad(2.0)  # stay clear of the hard stops, as a real controller must
MAX_STEPS = 60


@dataclasses.dataclass(frozen=True)
class IKSolution:
    qpos: np.ndarray  # (n_joints,) radians
    pos_error_m: float
    rot_error_rad: float


def camera_quat(forward: np.ndarray, up_hint: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) of a MuJoCo camera frame looking along `forward` with image-up near `up_hint`."""
    z = -np.asarray(forward, dtype=np.float64)
    z /= np.linalg.norm(z)
    x = np.cross(np.asarray(up_hint, dtype=np.float64), z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.stack([x, y, z], axis=1).ravel())
    return quat


def site_pose_error(
    physics: mjcf.Physics, site: mjcf.Element, target_pos: np.ndarray, target_quat: np.ndarray
):
    """(position error in m, rotation error in rad) of `site` against a target pose."""
    bound = physics.bind(site)
    site_quat = np.empty(4)
    mujoco.mju_mat2Quat(site_quat, np.asarray(bound.xmat, dtype=np.float64))
    dot = abs(float(np.dot(site_quat, target_quat)))
    return float(np.linalg.norm(target_pos - bound.xpos)), 2.0 * float(np.arccos(min(1.0, dot)))


def solve_site_pose(
    physics: mjcf.Physics,
    site: mjcf.Element,
    joints: Sequence[mjcf.Element],
    target_pos: np.ndarray,
    target_quat: np.ndarray,
    initial_qpos: np.ndarray,
    joint_limits: np.ndarray,
) -> IKSolution | None:
    """Joint positions that put `site` at the target pose starting from `initial_qpos`, or None.

    Uses `dm_control.utils.inverse_kinematics.qpos_from_site_pose` in place on `physics` (it ignores joint
    limits), then rejects solutions outside the limits (with a margin) or with a residual above tolerance.
    Leaves `physics` at the solution (or at the rejected end point).
    """
    bound = physics.bind(joints)
    bound.qpos = initial_qpos
    inverse_kinematics.qpos_from_site_pose(
        physics,
        site.full_identifier,
        target_pos=target_pos,
        target_quat=target_quat,
        joint_names=[j.full_identifier for j in joints],
        tol=1e-6,
        max_steps=MAX_STEPS,
        inplace=True,
    )
    qpos = np.array(bound.qpos, dtype=np.float64)
    pos_err, rot_err = site_pose_error(physics, site, target_pos, target_quat)
    inside = np.all(qpos >= joint_limits[:, 0] + JOINT_LIMIT_MARGIN_RAD) and np.all(
        qpos <= joint_limits[:, 1] - JOINT_LIMIT_MARGIN_RAD
    )
    if not inside or pos_err > POS_TOLERANCE_M or rot_err > ROT_TOLERANCE_RAD:
        return None
    return IKSolution(qpos, pos_err, rot_err)


def solve_first_feasible(
    physics: mjcf.Physics,
    site: mjcf.Element,
    joints: Sequence[mjcf.Element],
    joint_limits: np.ndarray,
    target_poses: Iterable[tuple[np.ndarray, np.ndarray]],
    initial_qposes: Sequence[np.ndarray],
    is_valid: Callable[[mjcf.Physics], bool] = lambda physics: True,
) -> IKSolution | None:
    """Tries target poses in order, each from every initial guess in order; the first valid solution wins.

    `is_valid` is evaluated at the solved state (e.g. the arm stays above the table).
    """
    for target_pos, target_quat in target_poses:
        for initial_qpos in initial_qposes:
            solution = solve_site_pose(
                physics, site, joints, target_pos, target_quat, initial_qpos, joint_limits
            )
            if solution is not None and is_valid(physics):
                return solution
    return None

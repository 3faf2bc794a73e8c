"""Rigid transforms as 4×4 numpy arrays: construction, inversion, errors and interpolation."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

Pose = NDArray[np.float64]
"""A homogeneous transform (4×4): rotation and translation [m]."""


def make_pose(
    xyz: Sequence[float] = (0.0, 0.0, 0.0),
    quat_xyzw: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
) -> Pose:
    """A pose from a position [m] and a quaternion (x, y, z, w), normalised here."""
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_quat(np.asarray(quat_xyzw, dtype=float)).as_matrix()
    pose[:3, 3] = np.asarray(xyz, dtype=float)
    return pose


def pose_from_rpy(xyz: Sequence[float], rpy: Sequence[float]) -> Pose:
    """A pose from a position [m] and URDF roll-pitch-yaw [rad] (fixed axes x, y, z)."""
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("xyz", np.asarray(rpy, dtype=float)).as_matrix()
    pose[:3, 3] = np.asarray(xyz, dtype=float)
    return pose


def translation(dx: float, dy: float, dz: float) -> Pose:
    """A pure translation [m]."""
    pose = np.eye(4)
    pose[:3, 3] = (dx, dy, dz)
    return pose


def quaternion_xyzw(pose: Pose) -> NDArray[np.float64]:
    """The orientation of ``pose`` as a unit quaternion (x, y, z, w)."""
    return np.asarray(pin.Quaternion(np.asarray(pose[:3, :3])).coeffs(), dtype=float)


def inverse(pose: Pose) -> Pose:
    """The inverse transform."""
    out = np.eye(4)
    rot_t = pose[:3, :3].T
    out[:3, :3] = rot_t
    out[:3, 3] = -rot_t @ pose[:3, 3]
    return out


def position_error(a: Pose, b: Pose) -> float:
    """Distance between the origins of two poses [m]."""
    d = a[:3, 3] - b[:3, 3]
    return math.sqrt(float(d @ d))


def rotation_error(a: Pose, b: Pose) -> float:
    """Angle of the rotation between two orientations [rad]."""
    w = pin.log3(a[:3, :3].T @ b[:3, :3])
    return math.sqrt(float(w @ w))


def interpolate(a: Pose, b: Pose, fractions: Sequence[float] | NDArray[np.float64]) -> list[Pose]:
    """Poses between ``a`` (0) and ``b`` (1): position linear, orientation by slerp.

    The orientation follows the geodesic ``R_a · exp(f · log(R_aᵀ R_b))``, which is slerp.
    """
    axis_angle = pin.log3(a[:3, :3].T @ b[:3, :3])
    out: list[Pose] = []
    for f in np.asarray(fractions, dtype=float):
        pose = np.eye(4)
        pose[:3, :3] = a[:3, :3] @ pin.exp3(f * axis_angle)
        pose[:3, 3] = (1.0 - f) * a[:3, 3] + f * b[:3, 3]
        out.append(pose)
    return out

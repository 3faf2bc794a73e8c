"""Rigid transforms as 4×4 matrices, converted to and from the wire's Pose (scipy rotations)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from schemas.geometry import Point, Pose, Quaternion, Transform

Matrix = NDArray[np.float64]


def make(xyz: Sequence[float], quat_xyzw: Sequence[float] = (0.0, 0.0, 0.0, 1.0)) -> Matrix:
    """A 4×4 transform from a translation [m] and a quaternion (x, y, z, w)."""
    t = np.eye(4)
    t[:3, :3] = Rotation.from_quat(list(quat_xyzw)).as_matrix()
    t[:3, 3] = list(xyz)
    return t


def from_rpy(xyz: Sequence[float], rpy: Sequence[float]) -> Matrix:
    """A 4×4 transform from a translation [m] and URDF roll-pitch-yaw [rad] (fixed XYZ)."""
    return make(xyz, Rotation.from_euler("xyz", list(rpy)).as_quat())


def from_pose(pose: Pose) -> Matrix:
    """A 4×4 transform from a wire Pose."""
    return make(pose.position.as_list(), pose.orientation.as_list())


def to_pose(t: Matrix) -> Pose:
    """A wire Pose from a 4×4 transform."""
    x, y, z, w = (float(c) for c in Rotation.from_matrix(t[:3, :3]).as_quat())
    p = t[:3, 3]
    return Pose(Point(float(p[0]), float(p[1]), float(p[2])), Quaternion(x, y, z, w))


def to_transform(t: Matrix) -> Transform:
    """A wire Transform from a 4×4 transform."""
    pose = to_pose(t)
    return Transform(pose.position, pose.orientation)


def inverse(t: Matrix) -> Matrix:
    """The inverse of a rigid transform."""
    inv = np.eye(4)
    r = t[:3, :3].T
    inv[:3, :3] = r
    inv[:3, 3] = -r @ t[:3, 3]
    return inv


def yaw_pose(x: float, y: float, z: float, yaw: float) -> Pose:
    """A pose at (x, y, z) [m] rotated by ``yaw`` [rad] about z."""
    return to_pose(make((x, y, z), Rotation.from_euler("z", yaw).as_quat()))


def angle_between(a: Matrix, b: Matrix) -> float:
    """The rotation angle between the orientations of two transforms [rad]."""
    return float(Rotation.from_matrix(a[:3, :3].T @ b[:3, :3]).magnitude())


def look_at(eye: Sequence[float], target: Sequence[float]) -> Matrix:
    """The pose of a camera's optical frame (z forward, x right, y down) at ``eye`` [m] looking at
    ``target`` [m], its image upright (x horizontal) unless it looks straight up or down."""
    z = np.asarray(target, dtype=float) - np.asarray(eye, dtype=float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:  # looking along the vertical: keep the world's x to the right
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    t = np.eye(4)
    t[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    t[:3, 3] = list(eye)
    return t

"""Poses as 4×4 matrices for drawing, converted with pinocchio (already loaded for kinematics).

The shared :mod:`objectgrabber.transforms` uses scipy, whose import alone costs the viewer
about a second of start-up; pinocchio's SE3 does the same conversions.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from schemas.geometry import Pose

Matrix = NDArray[np.float64]


def from_xyz_rpy(xyz: Sequence[float], rpy: Sequence[float]) -> Matrix:
    """A 4×4 transform from a translation [m] and URDF roll-pitch-yaw [rad] (fixed x, y, z)."""
    t = np.eye(4)
    t[:3, :3] = pin.rpy.rpyToMatrix(*(float(a) for a in rpy))
    t[:3, 3] = [float(v) for v in xyz]
    return t


def from_xyz_quat(xyz: Sequence[float], quat_xyzw: Sequence[float]) -> Matrix:
    """A 4×4 transform from a translation [m] and a unit quaternion (x, y, z, w)."""
    values = np.array([*xyz, *quat_xyzw], dtype=float)
    return np.asarray(pin.XYZQUATToSE3(values).homogeneous, dtype=float)


def from_pose(pose: Pose) -> Matrix:
    """A 4×4 transform from a wire Pose (position [m], orientation quaternion)."""
    return from_xyz_quat(pose.position.as_list(), pose.orientation.as_list())

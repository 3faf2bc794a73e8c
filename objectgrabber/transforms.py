"""Rigid transforms as 4×4 homogeneous matrices, and their conversion to and from the wire's Pose.

The one transform module of the project. A transform is a :data:`Matrix`; name a variable after
the two frames it relates, in monogram notation: ``X_world_grip`` is the pose of the generic
gripper frame in ``world`` (it maps gripper coordinates to world coordinates), so
``X_world_obj = X_world_grip @ X_grip_obj`` and ``inverse(X_a_b) == X_b_a``. Lengths are in
metres, angles in radians, quaternions (x, y, z, w).

The rotation maths is pinocchio's (already loaded by kinematics; its import is a fraction of
scipy's, which matters for services' start-up, and it is ~50× faster per call than scipy's
``Rotation``, which matters inside IK loops).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from schemas.geometry import Point, Pose, Quaternion, Transform

Matrix = NDArray[np.float64]
"""A rigid transform: a 4×4 homogeneous matrix (rotation, translation [m])."""

#: Decimals kept by :func:`canonical_pose` (positions [m]; quaternion components this close to
#: 0 or ±1 snap to it).
CANONICAL_DECIMALS = 12


def make(
    xyz: Sequence[float] = (0.0, 0.0, 0.0), quat_xyzw: Sequence[float] = (0.0, 0.0, 0.0, 1.0)
) -> Matrix:
    """A transform from a translation [m] and a quaternion (x, y, z, w), normalised here."""
    q = np.asarray(quat_xyzw, dtype=float)
    x = np.eye(4)
    x[:3, :3] = (
        pin.Quaternion(float(q[3]), float(q[0]), float(q[1]), float(q[2])).normalized().matrix()
    )
    x[:3, 3] = np.asarray(xyz, dtype=float)
    return x


def from_rpy(xyz: Sequence[float], rpy: Sequence[float]) -> Matrix:
    """A transform from a translation [m] and URDF roll-pitch-yaw [rad] (fixed axes x, y, z)."""
    x = np.eye(4)
    x[:3, :3] = pin.rpy.rpyToMatrix(*(float(a) for a in rpy))
    x[:3, 3] = np.asarray(xyz, dtype=float)
    return x


def rpy(x: Matrix) -> NDArray[np.float64]:
    """A transform's URDF roll-pitch-yaw [rad] (fixed axes x, y, z): :func:`from_rpy`'s inverse."""
    return np.asarray(pin.rpy.matrixToRpy(np.asarray(x)[:3, :3]), dtype=float)


def rotation_z(yaw: float, xyz: Sequence[float] = (0.0, 0.0, 0.0)) -> Matrix:
    """A turn by ``yaw`` [rad] about z, at the translation ``xyz`` [m]."""
    return from_rpy(xyz, (0.0, 0.0, yaw))


def translation(dx: float, dy: float, dz: float) -> Matrix:
    """A pure translation [m]."""
    x = np.eye(4)
    x[:3, 3] = (dx, dy, dz)
    return x


def from_rotation_vector(
    rotvec: Sequence[float] | NDArray[np.float64], xyz: Sequence[float] = (0.0, 0.0, 0.0)
) -> Matrix:
    """A turn about the unit axis of ``rotvec`` by its length [rad], at ``xyz`` [m]."""
    x = np.eye(4)
    x[:3, :3] = pin.exp3(np.asarray(rotvec, dtype=float))
    x[:3, 3] = np.asarray(xyz, dtype=float)
    return x


def rotation_vector(x: Matrix) -> NDArray[np.float64]:
    """The rotation of ``x`` as axis × angle [rad] (the inverse of :func:`from_rotation_vector`)."""
    return np.asarray(pin.log3(np.asarray(x[:3, :3])), dtype=float)


def from_axes(origin: ArrayLike, z_axis: ArrayLike, y_axis: ArrayLike) -> Matrix:
    """A frame from its origin [m] and its z and y axes (in the parent frame).

    ``y_axis`` is made orthogonal to ``z_axis``; x completes a right-handed frame.
    """
    z = np.asarray(z_axis, dtype=float)
    z = z / np.linalg.norm(z)
    y = np.asarray(y_axis, dtype=float)
    y = y - np.dot(y, z) * z
    y = y / np.linalg.norm(y)
    x = np.eye(4)
    x[:3, :3] = np.column_stack([np.cross(y, z), y, z])
    x[:3, 3] = np.asarray(origin, dtype=float)
    return x


def from_pose(pose: Pose) -> Matrix:
    """A transform from a wire Pose."""
    return make(pose.position.as_list(), pose.orientation.as_list())


def quaternion_xyzw(x: Matrix) -> NDArray[np.float64]:
    """The orientation of ``x`` as a unit quaternion (x, y, z, w)."""
    return np.asarray(pin.Quaternion(np.asarray(x[:3, :3])).coeffs(), dtype=float)


def to_pose(x: Matrix, canonical: bool = False) -> Pose:
    """A wire Pose from a transform (``canonical``: see :func:`canonical_pose`)."""
    if canonical:
        return canonical_pose(x[:3, 3], quaternion_xyzw(x))
    q = quaternion_xyzw(x)
    return Pose(
        Point(float(x[0, 3]), float(x[1, 3]), float(x[2, 3])),
        Quaternion(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
    )


def canonical_pose(xyz: ArrayLike, quat_xyzw: ArrayLike) -> Pose:
    """A wire Pose that always reads the same for the same transform (manip_query's replies).

    The quaternion has w ≥ 0 (if w = 0, its first non-zero component > 0); positions [m] and
    quaternion components within 1e-12 of 0 or ±1 are rounded (:data:`CANONICAL_DECIMALS`),
    which removes 1e-17 rounding noise only.
    """
    q = np.asarray(quat_xyzw, dtype=float)
    leading = q[3] if q[3] != 0.0 else next((c for c in q[:3] if c != 0.0), 1.0)
    q = -q if leading < 0.0 else q
    p = np.round(np.asarray(xyz, dtype=float), CANONICAL_DECIMALS) + 0.0  # -0.0 becomes 0.0
    # The other components keep their unit-norm value, which Quaternion's normalisation leaves
    # as it is (a rounded value would shift on decode).
    snapped = np.round(q)
    q = np.where(np.abs(q - snapped) < 10.0**-CANONICAL_DECIMALS, snapped, q) + 0.0
    return Pose(
        Point(float(p[0]), float(p[1]), float(p[2])),
        Quaternion(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
    )


def to_transform(x: Matrix) -> Transform:
    """A wire Transform (translation, rotation) from a transform."""
    pose = to_pose(x)
    return Transform(pose.position, pose.orientation)


def yaw_pose(x: float, y: float, z: float, yaw: float) -> Pose:
    """A wire Pose at (x, y, z) [m] turned by ``yaw`` [rad] about z."""
    return to_pose(rotation_z(yaw, (x, y, z)))


def inverse(x: Matrix) -> Matrix:
    """The inverse transform: ``inverse(X_a_b) == X_b_a``."""
    out = np.eye(4)
    r_t = x[:3, :3].T
    out[:3, :3] = r_t
    out[:3, 3] = -r_t @ x[:3, 3]
    return out


def gripper_target(X_ref_obj: Matrix, X_grip_obj: Matrix) -> Matrix:
    """Where the gripper goes to hold an object at ``X_ref_obj``: ``X_ref_grip``.

    manip_query's relative poses are ``X_grip_obj`` (the object in the generic gripper frame);
    see docs/interfaces.md, "Pose convention".
    """
    return X_ref_obj @ inverse(X_grip_obj)


def position_error(a: Matrix, b: Matrix) -> float:
    """The distance between the origins of two transforms [m]."""
    d = a[:3, 3] - b[:3, 3]
    return math.sqrt(float(d @ d))


def rotation_error(a: Matrix, b: Matrix) -> float:
    """The angle of the rotation between the orientations of two transforms [rad]."""
    w = pin.log3(a[:3, :3].T @ b[:3, :3])
    return math.sqrt(float(w @ w))


def interpolate(
    a: Matrix, b: Matrix, fractions: Sequence[float] | NDArray[np.float64]
) -> list[Matrix]:
    """Transforms between ``a`` (0) and ``b`` (1): position linear, orientation by slerp.

    The orientation follows the geodesic ``R_a · exp(f · log(R_aᵀ R_b))``, which is slerp.
    """
    axis_angle = pin.log3(a[:3, :3].T @ b[:3, :3])
    out: list[Matrix] = []
    for f in np.asarray(fractions, dtype=float):
        x = np.eye(4)
        x[:3, :3] = a[:3, :3] @ pin.exp3(f * axis_angle)
        x[:3, 3] = (1.0 - f) * a[:3, 3] + f * b[:3, 3]
        out.append(x)
    return out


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

"""Rigid transforms for manip_query: scipy's ``RigidTransform`` and the wire ``Pose``.

Pose convention (DESIGN §2): manip_query's poses are ``T_grip_obj``, the object frame in the generic
gripper frame. For an object pose ``T_ref_obj`` the gripper goes to
``T_ref_grip = T_ref_obj · inv(T_grip_obj)`` (:func:`gripper_target`). Placing uses the same
relative poses applied to the *desired* object pose. Lengths are in metres.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import RigidTransform, Rotation

from schemas.geometry import Point, Pose, Quaternion

#: Decimals kept in reply positions [m] (and the snapping of quaternion components to 0 or ±1):
#: removes 1e-17 rounding noise only.
REPLY_DECIMALS = 12


def pose_to_transform(pose: Pose) -> RigidTransform:
    """The rigid transform of a wire pose."""
    return RigidTransform.from_components(
        pose.position.as_list(), Rotation.from_quat(pose.orientation.as_list())
    )


def transform_to_pose(transform: RigidTransform) -> Pose:
    """A wire pose for ``transform``, canonical quaternion (w ≥ 0, then first non-zero > 0)."""
    translation, rotation = transform.as_components()
    position = np.round(translation, REPLY_DECIMALS) + 0.0  # + 0.0 turns -0.0 into 0.0
    quat = rotation.as_quat(canonical=True)
    # Snap components within 1e-12 of 0 or ±1; others keep scipy's unit-norm value, which
    # Quaternion's normalisation then leaves as it is (a rounded value would shift on decode).
    snapped = np.round(quat)
    quat = np.where(np.abs(quat - snapped) < 10.0**-REPLY_DECIMALS, snapped, quat) + 0.0
    return Pose(
        position=Point(x=float(position[0]), y=float(position[1]), z=float(position[2])),
        orientation=Quaternion(
            x=float(quat[0]), y=float(quat[1]), z=float(quat[2]), w=float(quat[3])
        ),
    )


def gripper_target(object_pose: Pose, object_in_gripper: Pose) -> Pose:
    """Where the gripper goes: ``T_ref_grip = T_ref_obj · inv(T_grip_obj)`` (in ``ref``'s frame)."""
    target = pose_to_transform(object_pose) * pose_to_transform(object_in_gripper).inv()
    return transform_to_pose(target)


def gripper_in_object(origin: ArrayLike, z_axis: ArrayLike, y_axis: ArrayLike) -> RigidTransform:
    """The gripper frame in the object frame from its origin [m] and its z and y axes.

    ``y_axis`` is made orthogonal to ``z_axis``; x completes a right-handed frame.
    """
    z = np.asarray(z_axis, dtype=float)
    z = z / np.linalg.norm(z)
    y = np.asarray(y_axis, dtype=float)
    y = y - np.dot(y, z) * z
    y = y / np.linalg.norm(y)
    x = np.cross(y, z)
    return RigidTransform.from_components(
        np.asarray(origin, dtype=float), Rotation.from_matrix(np.column_stack([x, y, z]))
    )


def same_transform(a: RigidTransform, b: RigidTransform, tolerance: float = 1e-9) -> bool:
    """Whether two transforms agree within ``tolerance`` [m and rad]."""
    delta = a.inv() * b
    translation, rotation = delta.as_components()
    return bool(np.linalg.norm(translation) <= tolerance and rotation.magnitude() <= tolerance)

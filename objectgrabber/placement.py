"""Where an object is against where it should be, and where a stacked object goes.

Poses are in ``system_ref_frame``; an object's yaw is compared modulo its symmetry about z
(the block looks the same after a half turn; a can at any angle).
"""

from __future__ import annotations

import math

from objectgrabber import transforms as tf
from robots.catalogue import ObjectSpec
from schemas.geometry import Header, Pose, PoseStamped


def yaw_of(pose: Pose) -> float:
    """The rotation about z of a pose whose z axis is (nearly) vertical [rad]."""
    rotation = tf.from_pose(pose)[:3, :3]
    return math.atan2(float(rotation[1, 0]), float(rotation[0, 0]))


def z_fold(spec: ObjectSpec) -> int:
    """How many times a turn about z maps the object onto itself (0: any angle)."""
    for symmetry in spec.effective_symmetries():
        if symmetry.axis == "z":
            return symmetry.fold
    return 1


def yaw_error(a: Pose, b: Pose, fold: int) -> float:
    """The smallest yaw between two poses of an object with ``fold``-fold z symmetry [rad]."""
    if fold == 0:
        return 0.0
    period = 2.0 * math.pi / fold
    d = (yaw_of(a) - yaw_of(b)) % period
    return min(d, period - d)


def placement_error(seen: Pose, wanted: Pose, spec: ObjectSpec) -> tuple[float, float, float]:
    """(horizontal distance [m], height difference [m], yaw error [rad]) of ``seen`` from
    ``wanted``."""
    s, w = seen.position, wanted.position
    return (
        math.hypot(s.x - w.x, s.y - w.y),
        s.z - w.z,
        yaw_error(seen, wanted, z_fold(spec)),
    )


def stack_pose(
    below: Pose, below_spec: ObjectSpec, held_spec: ObjectSpec, dropoff: Pose | None
) -> PoseStamped:
    """Where ``held_spec`` goes on top of the object at ``below``: its bottom face on the
    other's top face; x, y and yaw from ``dropoff`` when given, else from the object below."""
    z = below.position.z + below_spec.top + held_spec.top
    source = dropoff if dropoff is not None else below
    pose = tf.yaw_pose(source.position.x, source.position.y, z, yaw_of(source))
    return PoseStamped(pose, Header("system_ref_frame"))


def distance_xy(a: Pose, b: Pose) -> float:
    """Horizontal distance between two poses [m]."""
    return math.hypot(a.position.x - b.position.x, a.position.y - b.position.y)

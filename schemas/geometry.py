"""Geometry messages: points, quaternions, poses and transforms (ROS geometry_msgs names).

Every float on the wire is finite: NaN and infinity are rejected at decode time by the bounds on
:data:`Finite`. A quaternion within 0.01 of unit norm is normalised; any other is rejected.
"""

from __future__ import annotations

import math
from typing import Annotated

import msgspec

#: A finite float [any unit]; the bound rejects NaN and infinity when decoding.
Finite = Annotated[float, msgspec.Meta(ge=-1e9, le=1e9)]

#: Largest accepted deviation of a quaternion's norm from 1.
QUATERNION_NORM_TOLERANCE = 0.01


class Point(msgspec.Struct, forbid_unknown_fields=True):
    """A position [m]."""

    x: Finite
    y: Finite
    z: Finite

    def as_list(self) -> list[float]:
        """The position as [x, y, z] [m]."""
        return [self.x, self.y, self.z]


class Quaternion(msgspec.Struct, forbid_unknown_fields=True):
    """An orientation as a unit quaternion (x, y, z, w), normalised on construction."""

    x: Finite = 0.0
    y: Finite = 0.0
    z: Finite = 0.0
    w: Finite = 1.0

    def __post_init__(self) -> None:
        norm = math.sqrt(self.x**2 + self.y**2 + self.z**2 + self.w**2)
        if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
            raise ValueError(
                f"quaternion norm {norm:.6f} is not within {QUATERNION_NORM_TOLERANCE} of 1"
            )
        if abs(norm - 1.0) > 1e-12:  # re-normalising a unit quaternion could flip its last bit
            self.x, self.y, self.z, self.w = (c / norm for c in (self.x, self.y, self.z, self.w))

    def as_list(self) -> list[float]:
        """The quaternion as [x, y, z, w] (scipy's scalar-last order)."""
        return [self.x, self.y, self.z, self.w]


class Pose(msgspec.Struct, forbid_unknown_fields=True):
    """A pose: position [m] and orientation."""

    position: Point
    orientation: Quaternion = msgspec.field(default_factory=Quaternion)


class Header(msgspec.Struct, forbid_unknown_fields=True):
    """The frame a pose is expressed in and its time stamp [s]."""

    frame_id: str = "system_ref_frame"
    stamp: Finite = 0.0


class PoseStamped(msgspec.Struct, forbid_unknown_fields=True):
    """A pose in a named frame."""

    pose: Pose
    header: Header = msgspec.field(default_factory=Header)


class Transform(msgspec.Struct, forbid_unknown_fields=True):
    """A rigid transform: translation [m] and rotation."""

    translation: Point
    rotation: Quaternion = msgspec.field(default_factory=Quaternion)


class TransformStamped(msgspec.Struct, forbid_unknown_fields=True):
    """The pose of ``child_frame_id`` in ``header.frame_id``."""

    header: Header
    child_frame_id: str
    transform: Transform

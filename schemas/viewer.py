"""What the 3D viewer shows beyond the standard keys: the current object_grabber goal's key poses.

object_grabber may publish :class:`GoalKeyPoses` on ``grabber/<fleet>/object_grabber/key_poses``
(:func:`key_poses_key`) once it has computed a goal's key poses; ``grabber view`` draws them when
they are published and shows nothing extra otherwise. Every pose is in ``world``.
"""

from __future__ import annotations

import msgspec

from schemas.geometry import PoseStamped
from schemas.keys import OBJECT_GRABBER, service_key

#: Key of the publication, relative to ``grabber/<fleet>/``.
KEY_POSES = f"{OBJECT_GRABBER}/key_poses"


def key_poses_key(fleet: str) -> str:
    """``grabber/<fleet>/object_grabber/key_poses``."""
    return service_key(fleet, KEY_POSES)


class GoalKeyPoses(msgspec.Struct):
    """The key poses of one object_grabber goal, all in ``world``.

    ``object_pose`` is the goal's object frame (where the object is for GRAB_OBJECT, where it
    should be for DROPOFF_OBJECT); ``approach``, ``grasp`` and ``depart`` are the generic gripper
    frame's poses for the chosen option (``grasp`` is the place pose of a drop-off).
    """

    goal_id: str
    action_code: int
    object_id: int
    object_pose: PoseStamped
    approach: PoseStamped
    grasp: PoseStamped
    depart: PoseStamped

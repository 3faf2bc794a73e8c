"""Key poses of a grab or a drop-off from an object pose and manip_query's relative poses.

manip_query returns ``X_grip_obj`` (the object frame relative to the generic gripper frame);
for an object pose ``X_ref_obj`` the gripper goes to ``X_ref_grip = X_ref_obj · inv(X_grip_obj)``
(:func:`objectgrabber.transforms.gripper_target`).
The same three relative poses serve placing: applied to the *desired* object pose they give the
drop-off approach, place and depart poses.
"""

from __future__ import annotations

from dataclasses import dataclass

from objectgrabber import transforms as tf
from schemas.geometry import Header, Pose, PoseStamped


@dataclass(frozen=True)
class KeyPoses:
    """Gripper poses in the object pose's frame: approach, grasp (or place) and depart."""

    approach: PoseStamped
    grasp: PoseStamped
    depart: PoseStamped


def gripper_pose(object_pose: PoseStamped, grip_obj: Pose) -> PoseStamped:
    """The generic gripper frame's pose that puts the object at ``object_pose``."""
    X_ref_grip = tf.gripper_target(tf.from_pose(object_pose.pose), tf.from_pose(grip_obj))
    return PoseStamped(
        tf.to_pose(X_ref_grip), Header(object_pose.header.frame_id, object_pose.header.stamp)
    )


def key_poses(object_pose: PoseStamped, approach: Pose, grasp: Pose, depart: Pose) -> KeyPoses:
    """The three gripper poses for one option (index-aligned relative poses)."""
    return KeyPoses(
        gripper_pose(object_pose, approach),
        gripper_pose(object_pose, grasp),
        gripper_pose(object_pose, depart),
    )


def backed_off(gripper: PoseStamped, distance: float) -> PoseStamped:
    """The gripper pose ``distance`` [m] back along its own z (away from what it faces)."""
    t = tf.from_pose(gripper.pose) @ tf.make([0.0, 0.0, -distance], [0.0, 0.0, 0.0, 1.0])
    return PoseStamped(tf.to_pose(t), Header(gripper.header.frame_id, gripper.header.stamp))

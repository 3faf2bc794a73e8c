"""Test helper: place the arm with placo IK and the executor's trajectory action (no cart_move)."""

from __future__ import annotations

from typing import Any

import numpy as np
import zenoh

from objectgrabber import transforms as tf
from objectgrabber.bus.action import ActionClient
from robots.spec import load_robot
from schemas.codes import GoalStatus
from schemas.geometry import Point, Pose, Quaternion
from schemas.trajectory import FollowJointTrajectoryResult, JointState
from services.cart_move.kinematics import arm_kinematics

#: Gripper-frame pose of the block for a top grasp: vacuum on the top face, jaws at the origin.
GRASP_Z = {"ur10": 0.0175, "baxter": 0.0}


def move_joints(
    session: zenoh.Session, fleet: str, start: list[float], goal: list[float], duration: float
) -> None:
    """A smooth joint move through the executor; asserts it succeeded."""
    joints = load_robot(fleet).arm.joints
    n = 40
    points = []
    for i in range(n + 1):
        s = i / n
        blend = 10 * s**3 - 15 * s**4 + 6 * s**5
        points.append(
            {
                "positions": [a + (b - a) * blend for a, b in zip(start, goal, strict=True)],
                "time_from_start": duration * s,
            }
        )
    client: ActionClient[Any, FollowJointTrajectoryResult] = ActionClient(
        session, f"grabber/{fleet}/follow_joint_trajectory", FollowJointTrajectoryResult
    )
    outcome = client.run({"trajectory": {"joint_names": joints, "points": points}}, timeout=120)
    assert outcome.status == GoalStatus.SUCCEEDED, outcome.result


def gripper_target(block: Pose, fleet: str, lift: float = 0.0) -> np.ndarray:
    """The generic gripper frame's world pose for a top grasp of ``block``, ``lift`` m above."""
    grip_obj = Pose(Point(0.0, 0.0, GRASP_Z[fleet] + lift), Quaternion(0.0, 1.0, 0.0, 0.0))
    return tf.from_pose(block) @ tf.inverse(tf.from_pose(grip_obj))


def arm_joints(state: JointState, fleet: str) -> list[float]:
    """The arm's joints from a joint_states message."""
    return list(state.position[: len(load_robot(fleet).arm.joints)])


def place_at_block(
    session: zenoh.Session, fleet: str, block: Pose, current: list[float]
) -> list[float]:
    """Move to 0.1 m above the block, then down to the grasp pose; return the grasp joints."""
    kin = arm_kinematics(fleet)
    above = kin.ik(gripper_target(block, fleet, 0.1), np.asarray(current))
    at = kin.ik(gripper_target(block, fleet), above)
    move_joints(session, fleet, current, [float(v) for v in above], 3.0)
    move_joints(session, fleet, [float(v) for v in above], [float(v) for v in at], 1.5)
    return [float(v) for v in at]

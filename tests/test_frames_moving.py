"""The frames service's moving frames: the robot's links from joint positions, checked against
cart_move's kinematics (placo) at random arm configurations."""

from __future__ import annotations

import time

import numpy as np
import pytest

from objectgrabber import transforms as tf
from objectgrabber.frame_tree import FrameTree, NotConnectedError
from robots.kinematics import LinkPoses, NoJointStatesError, kinematic_urdf
from robots.spec import load_robot


@pytest.mark.parametrize("robot", ["ur10", pytest.param("baxter", marks=pytest.mark.slow)])
def test_tool_frame_matches_cart_moves_kinematics(robot: str) -> None:
    from services.cart_move.kinematics import arm_kinematics

    spec = load_robot(robot)
    start = time.perf_counter()
    links = LinkPoses(kinematic_urdf(spec))
    load_time = time.perf_counter() - start
    assert load_time < 1.0, load_time  # no mesh is parsed (placo's load takes seconds)
    tree = FrameTree(spec.frames, links=links)
    with pytest.raises(NoJointStatesError):
        tree.lookup("world", "generic_gripper_frame")
    kin = arm_kinematics(robot)
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = kin.random_joints(rng)
        links.update(1.0, spec.arm.joints, list(q))
        X_world_grip = tree.lookup("world", "generic_gripper_frame")
        expected = kin.fk(q)
        assert tf.position_error(X_world_grip, expected) < 1e-9
        assert tf.rotation_error(X_world_grip, expected) < 1e-9
        # any pair: the tool in system_ref_frame, and the inverse lookup
        X_grip_world = tree.lookup("generic_gripper_frame", "world")
        assert tf.position_error(tf.inverse(X_grip_world), expected) < 1e-9
    assert links.stamp == 1.0


def test_static_pairs_need_no_joint_states() -> None:
    spec = load_robot("ur10")
    tree = FrameTree(spec.frames, links=LinkPoses(kinematic_urdf(spec)))
    X_tool_grip = tree.lookup("tool0", "generic_gripper_frame")
    assert X_tool_grip[2, 3] == pytest.approx(0.02)
    with pytest.raises(NotConnectedError):
        FrameTree(spec.frames).lookup("world", "generic_gripper_frame")

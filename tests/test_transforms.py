"""The one transform module: construction, wire conversion, inverse, errors, interpolation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from objectgrabber import example_task
from objectgrabber import transforms as tf
from schemas.geometry import Point, Pose, Quaternion

YAW = example_task.PICK_YAW
Z = example_task.BLOCK_Z


def test_a_pose_survives_the_round_trip_through_a_matrix() -> None:
    pose = tf.yaw_pose(0.5, -0.35, Z, YAW)
    back = tf.to_pose(tf.from_pose(pose))
    assert back.position.as_list() == pytest.approx([0.5, -0.35, Z], abs=1e-12)
    assert back.orientation.as_list() == pytest.approx(
        [0.0, 0.0, math.sin(YAW / 2), math.cos(YAW / 2)], abs=1e-12
    )


def test_make_normalises_the_quaternion_and_matches_rpy() -> None:
    half = math.sin(math.pi / 4)
    by_quat = tf.make((1.0, 2.0, 3.0), (0.0, 0.0, 2 * half, 2 * half))  # norm 2
    by_rpy = tf.from_rpy((1.0, 2.0, 3.0), (0.0, 0.0, math.pi / 2))
    assert np.allclose(by_quat, by_rpy, atol=1e-12)
    assert np.allclose(by_quat[:3, :3] @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)


def test_inverse_undoes_a_transform() -> None:
    X_a_b = tf.make((0.1, -0.2, 0.3), (0.2, 0.3, 0.4, 0.8))
    assert np.allclose(X_a_b @ tf.inverse(X_a_b), np.eye(4), atol=1e-12)
    assert np.allclose(tf.inverse(tf.inverse(X_a_b)), X_a_b, atol=1e-12)


def test_gripper_target_puts_the_held_object_at_its_pose() -> None:
    X_ref_obj = tf.from_pose(tf.yaw_pose(0.5, -0.35, Z, YAW))
    X_grip_obj = tf.make((0.0, 0.0, 0.0175), (0.0, 1.0, 0.0, 0.0))  # vacuum on the top face
    X_ref_grip = tf.gripper_target(X_ref_obj, X_grip_obj)
    assert np.allclose(X_ref_grip @ X_grip_obj, X_ref_obj, atol=1e-12)
    assert X_ref_grip[2, 3] == pytest.approx(Z + 0.0175)


def test_errors_measure_distance_and_angle() -> None:
    a = tf.rotation_z(0.0)
    b = tf.rotation_z(0.3, (0.3, 0.4, 0.0))
    assert tf.position_error(a, b) == pytest.approx(0.5)
    assert tf.rotation_error(a, b) == pytest.approx(0.3)


def test_interpolate_is_linear_in_position_and_slerp_in_rotation() -> None:
    a = tf.rotation_z(0.0)
    b = tf.rotation_z(1.0, (1.0, 0.0, 0.0))
    start, middle, end = tf.interpolate(a, b, [0.0, 0.5, 1.0])
    assert np.allclose(start, a) and np.allclose(end, b)
    assert middle[:3, 3] == pytest.approx([0.5, 0.0, 0.0])
    assert tf.rotation_error(a, middle) == pytest.approx(0.5)


def test_from_axes_builds_a_right_handed_frame() -> None:
    X = tf.from_axes((0.0, 0.0, 0.1), z_axis=(0.0, 0.0, -2.0), y_axis=(0.0, 1.0, 0.5))
    assert np.allclose(X[:3, :3] @ X[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(X[:3, :3]) == pytest.approx(1.0)
    assert np.allclose(X[:3, 2], [0.0, 0.0, -1.0]) and np.allclose(X[:3, 1], [0.0, 1.0, 0.0])


def test_canonical_pose_fixes_the_sign_and_the_rounding_noise() -> None:
    pose = tf.canonical_pose([1e-17, -0.0, 0.0175], [-1e-17, -1.0, 0.0, -0.0])
    assert pose == Pose(Point(0.0, 0.0, 0.0175), Quaternion(0.0, 1.0, 0.0, 0.0))
    flipped = tf.to_pose(tf.make((0.0, 0.0, 0.0), (0.0, 0.0, -0.6, -0.8)), canonical=True)
    assert flipped.orientation.as_list() == pytest.approx([0.0, 0.0, 0.6, 0.8])


def test_a_rotation_vector_survives_the_round_trip() -> None:
    rotvec = np.array([0.1, -0.2, 0.3])
    X = tf.from_rotation_vector(rotvec, (1.0, 2.0, 3.0))
    assert tf.rotation_vector(X) == pytest.approx(rotvec)
    assert tf.rotation_error(np.eye(4), X) == pytest.approx(float(np.linalg.norm(rotvec)))
    assert X[:3, 3] == pytest.approx([1.0, 2.0, 3.0])

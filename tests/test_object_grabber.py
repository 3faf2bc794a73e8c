"""Process level, both fleets, the same client code: the object grabber end to end.

The block's final pose is read from the simulator; every action code runs at least once; each
failure returns its code and the goal ends ABORTED; cancel stops the arm.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import threading
import time
from typing import Any

import pytest
from conftest import ROOT, FleetHandle, joint_states, joints_after, shared_fleet

from objectgrabber import transforms as tf
from objectgrabber.bus.action import ActionClient
from objectgrabber.bus.errors import GoalRejectedError
from objectgrabber.bus.subscriber import Subscriber
from objectgrabber.example_task import BLOCK_Z, PICK, PLACE
from objectgrabber.sdk import ObjectGrabber, SimClient, TaskFailed, object_pose
from objectgrabber.sdk.gripper import GripperClient
from schemas.codes import ActionCode, GoalStatus, GrabberReturn
from schemas.geometry import Point, Pose, Quaternion
from schemas.object_grabber import ObjectGrabberFeedback, ObjectGrabberGoal, ObjectGrabberResult
from schemas.viewer import GoalKeyPoses, key_poses_key

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", params=["ur10", "baxter"])
def fleet(request: pytest.FixtureRequest) -> FleetHandle:
    return shared_fleet(request.param)


@pytest.fixture
def fresh(fleet: FleetHandle) -> FleetHandle:
    """The fleet with its world reset and the arm at its waiting pose."""
    fleet.reset_world()
    return fleet


def client(fleet: FleetHandle) -> ActionClient[Any, ObjectGrabberResult]:
    return ActionClient(
        fleet.session,
        f"grabber/{fleet.name}/object_grabber",
        ObjectGrabberResult,
        ObjectGrabberFeedback,
    )


def run(fleet: FleetHandle, goal: ObjectGrabberGoal) -> tuple[GoalStatus, ObjectGrabberResult]:
    outcome = client(fleet).run(goal, timeout=120)
    return outcome.status, outcome.result


def block_error(fleet: FleetHandle, goal: Pose) -> tuple[float, float]:
    block = tf.from_pose(SimClient(fleet.session, fleet.name).get_model_state("toy_block"))
    target = tf.from_pose(goal)
    angle = tf.rotation_error(block, target)
    return math.dist(block[:3, 3], target[:3, 3]), min(angle, abs(math.pi - angle))


def test_example_client_moves_the_block(fresh: FleetHandle) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "examples.object_grabber_client",
            "--fleet",
            fresh.name,
            "--connect",
            fresh.endpoint,
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "[3/3] drop it off" in proc.stdout and "approach" in proc.stdout
    position, yaw = block_error(fresh, PLACE.pose)
    assert position < 0.01 and yaw < math.radians(3.0), (position, math.degrees(yaw))
    block = SimClient(fresh.session, fresh.name).get_model_state("toy_block")
    assert block.position.z == pytest.approx(0.7925, abs=0.002)  # resting on the table
    assert not GripperClient(fresh.session, fresh.name).holding()


def test_feedback_names_every_stage_in_order(fresh: FleetHandle) -> None:
    """The approach and the descent run as one trajectory (no hand-off between them), yet the
    feedback still names each stage in turn, with progress that never goes back."""
    seen: list[ObjectGrabberFeedback] = []
    grabber = ObjectGrabber(fresh.session, fresh.name, feedback=seen.append)
    grabber.grab(1000, PICK)
    stages = [fb.stage for i, fb in enumerate(seen) if i == 0 or seen[i - 1].stage != fb.stage]
    assert stages == ["plan", "open", "approach", "descend", "grasp", "verify", "depart", "done"]
    progress = [fb.progress for fb in seen]
    assert progress == sorted(progress) and progress[-1] == 1.0
    seen.clear()
    grabber.dropoff(1000, PLACE)
    stages = [fb.stage for i, fb in enumerate(seen) if i == 0 or seen[i - 1].stage != fb.stage]
    assert stages == ["verify", "plan", "approach", "place", "release", "depart", "done"]
    progress = [fb.progress for fb in seen]
    assert progress == sorted(progress) and progress[-1] == 1.0


def test_a_preferred_strategy_that_is_not_available_falls_back(fresh: FleetHandle) -> None:
    """The grabber asks for the preferred strategy's poses together with the strategy list; a
    preference manip_query refuses costs nothing: the first available strategy is taken."""
    result = ObjectGrabber(fresh.session, fresh.name).grab(1000, PICK, grasp_option=99)
    assert result.return_code == 0 and "strategy 0" in result.message, result
    assert GripperClient(fresh.session, fresh.name).holding()


def test_speed_factors_out_of_range_get_clear_codes(fresh: FleetHandle) -> None:
    """The goal's speed factor times the set one must lie in [0.01, 4]: outside, the goal ends
    SPEED_FACTOR_OUT_OF_RANGE before anything moves; a factor below 0.01 is refused on the wire
    (invalid_request naming the bound), not by a traceback in cart_move."""
    from objectgrabber.bus.errors import ServiceError

    grabber = ObjectGrabber(fresh.session, fresh.name)
    assert grabber.set_speed_factor(4.0).return_code == 0
    try:
        with pytest.raises(TaskFailed) as fast:
            grabber.move_to_waiting_pose(speed_factor=2.0)
    finally:
        grabber.set_speed_factor(1.0)
    assert fast.value.name == "SPEED_FACTOR_OUT_OF_RANGE" and "is 8" in fast.value.message
    assert grabber.set_speed_factor(0.1).return_code == 0
    try:
        with pytest.raises(TaskFailed) as slow:
            grabber.move_to_waiting_pose(speed_factor=0.05)
    finally:
        grabber.set_speed_factor(1.0)
    assert slow.value.name == "SPEED_FACTOR_OUT_OF_RANGE", slow.value
    with pytest.raises(ServiceError) as tiny:
        grabber.move_to_waiting_pose(speed_factor=1e-3)
    assert tiny.value.code == "invalid_request" and "0.01" in tiny.value.message
    assert grabber.move_to_waiting_pose(speed_factor=0.5).return_code == 0


def test_test_code_speed_factor_waiting_pose(fresh: FleetHandle) -> None:
    status, result = run(fresh, ObjectGrabberGoal(ActionCode.TEST_CODE))
    assert status == GoalStatus.SUCCEEDED and result.return_code == 0
    grabber = ObjectGrabber(fresh.session, fresh.name)
    away = object_pose(0.55, -0.2, 1.05)
    away.pose.orientation = Quaternion(0.0, 1.0, 0.0, 0.0)
    first = grabber.send(
        ObjectGrabberGoal(ActionCode.CART_MOVE_CURRENT_TO_CART_GOAL, object_frame=away)
    )
    back = grabber.move_to_waiting_pose()
    assert grabber.set_speed_factor(0.5).return_code == 0
    try:
        slow = grabber.send(
            ObjectGrabberGoal(ActionCode.CART_MOVE_CURRENT_TO_CART_GOAL, object_frame=away)
        )
    finally:
        grabber.set_speed_factor(1.0)
    assert slow.computed_move_time == pytest.approx(2 * first.computed_move_time, rel=0.02)
    assert back.computed_move_time > 0


def test_a_plan_right_after_a_reset_starts_from_the_reset_arm(fresh: FleetHandle) -> None:
    """The executor publishes the reset arm before it answers, so a plan sent right after the
    reply starts from the waiting pose (it used to start from the joints before the reset, and
    its execution failed: "plan … starts 1.9 rad away from the arm's joints")."""
    grabber = ObjectGrabber(fresh.session, fresh.name)
    sim = SimClient(fresh.session, fresh.name)
    away = object_pose(0.55, -0.2, 1.05)
    away.pose.orientation = Quaternion(0.0, 1.0, 0.0, 0.0)
    for _ in range(3):
        grabber.send(
            ObjectGrabberGoal(ActionCode.CART_MOVE_CURRENT_TO_CART_GOAL, object_frame=away)
        )
        sim.reset()
        assert grabber.move_to_waiting_pose().return_code == 0


def test_straddle_object(fresh: FleetHandle) -> None:
    announced = Subscriber(fresh.session, key_poses_key(fresh.name), GoalKeyPoses)
    try:
        status, result = run(fresh, ObjectGrabberGoal(ActionCode.STRADDLE_OBJECT, 1000, PICK))
        assert status == GoalStatus.SUCCEEDED, result
        poses = announced.latest or announced.wait(5.0)  # the chosen key poses, for viewers
    finally:
        announced.close()
    assert poses.action_code == ActionCode.STRADDLE_OBJECT and poses.object_id == 1000
    assert poses.grasp.pose.position.z == pytest.approx(
        {"ur10": BLOCK_Z + 0.0175, "baxter": BLOCK_Z}[fresh.name], abs=1e-6
    )
    assert poses.approach.pose.position.z == pytest.approx(poses.grasp.pose.position.z + 0.1)
    assert not GripperClient(fresh.session, fresh.name).holding()
    position, _ = block_error(fresh, PICK.pose)
    assert position < 0.005  # straddled, not pushed


def test_unknown_object(fresh: FleetHandle) -> None:
    status, result = run(fresh, ObjectGrabberGoal(ActionCode.GRAB_OBJECT, 4242, PICK))
    assert status == GoalStatus.ABORTED
    assert result.return_code == GrabberReturn.FAILED_OBJECT_UNKNOWN
    assert "4242" in result.message and "TOY_BLOCK_ID" in result.message


def test_unknown_action_code(fresh: FleetHandle) -> None:
    status, result = run(fresh, ObjectGrabberGoal(77))
    assert status == GoalStatus.ABORTED and result.return_code == GrabberReturn.ACTION_CODE_UNKNOWN


def test_out_of_reach_moves_nothing(fresh: FleetHandle) -> None:
    joints = joint_states(fresh.session, fresh.name)
    try:
        before = joints.wait(5.0).position
        far = object_pose(2.5, 1.5, BLOCK_Z)
        status, result = run(fresh, ObjectGrabberGoal(ActionCode.GRAB_OBJECT, 1000, far))
        assert status == GoalStatus.ABORTED
        assert result.return_code == GrabberReturn.FAILED_CANNOT_REACH, result
        after = joints_after(joints, 0.2).position
        assert after == pytest.approx(before, abs=1e-3)
    finally:
        joints.close()


def test_no_block_at_the_pick_up_pose(fresh: FleetHandle) -> None:
    sim = SimClient(fresh.session, fresh.name)
    sim.set_model_state("toy_block", Pose(Point(0.75, 0.3, 0.7925), Quaternion()))
    status, result = run(fresh, ObjectGrabberGoal(ActionCode.GRAB_OBJECT, 1000, PICK))
    assert status == GoalStatus.ABORTED
    assert result.return_code == GrabberReturn.FAILED_OBJECT_NOT_IN_GRIPPER, result
    assert not GripperClient(fresh.session, fresh.name).holding()


def test_dropoff_with_nothing_held(fresh: FleetHandle) -> None:
    status, result = run(fresh, ObjectGrabberGoal(ActionCode.DROPOFF_OBJECT, 1000, PLACE))
    assert status == GoalStatus.ABORTED
    assert result.return_code == GrabberReturn.FAILED_OBJECT_NOT_IN_GRIPPER


def test_second_goal_is_rejected_busy_and_cancel_stops_the_arm(fresh: FleetHandle) -> None:
    c = client(fresh)
    stages: list[ObjectGrabberFeedback] = []
    moving = threading.Event()

    def on_feedback(fb: ObjectGrabberFeedback) -> None:
        stages.append(fb)
        if fb.stage == "approach" and fb.progress > 0.2:
            moving.set()

    joints = joint_states(fresh.session, fresh.name)
    try:
        # slowly (speed 0.1), so that the cancel surely arrives mid-motion at --rate max; the
        # stop itself uses the arm's full limits
        slow = ObjectGrabberGoal(ActionCode.GRAB_OBJECT, 1000, PICK, speed_factor=0.1)
        goal = c.send_goal(slow, on_feedback)
        with pytest.raises(GoalRejectedError, match="busy"):
            c.send_goal(ObjectGrabberGoal(ActionCode.TEST_CODE))
        assert moving.wait(60), [f.stage for f in stages]
        t_cancel = time.monotonic()
        goal.cancel()
        outcome = goal.result(timeout=30)
        assert time.monotonic() - t_cancel < 1.0  # wall clock, cancel to result
        assert outcome.status == GoalStatus.CANCELED
        assert outcome.result.return_code == GrabberReturn.OBJECT_GRABBER_CANCELLED
        assert "holding" in outcome.result.message
        # the arm driver stopped the arm within 1 s of simulated time, within its limits
        stopped = re.search(r"stopped in ([0-9.]+) s", outcome.result.message)
        assert stopped is not None, outcome.result.message
        assert float(stopped.group(1)) < 1.0
        assert max(abs(v) for v in joints_after(joints, 0.1).velocity) < 0.02
        # the server keeps serving
        status, _ = run(fresh, ObjectGrabberGoal(ActionCode.TEST_CODE))
        assert status == GoalStatus.SUCCEEDED
    finally:
        joints.close()


def test_sdk_raises_typed_errors(fresh: FleetHandle) -> None:
    grabber = ObjectGrabber(fresh.session, fresh.name)
    with pytest.raises(TaskFailed) as err:
        grabber.dropoff(1000, PLACE)
    assert err.value.name == "FAILED_OBJECT_NOT_IN_GRIPPER"
    assert err.value.status == GoalStatus.ABORTED

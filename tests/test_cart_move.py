"""Process level, both robots: the cart_move action server (every command code, straight lines,
timing, collisions, bad input) and the ArmMotionCommander SDK."""

from __future__ import annotations

import time
from typing import Any

import msgspec
import numpy as np
import pytest
from conftest import FleetHandle, joint_states, joints_after, run_cli, shared_fleet

from objectgrabber import transforms as tf
from objectgrabber.bus.action import ActionClient
from objectgrabber.bus.errors import GoalRejectedError, ServiceError
from objectgrabber.sdk import SimClient
from objectgrabber.sdk.arm import ArmMotionCommander
from objectgrabber.sdk.errors import MotionFailed
from robots.spec import load_robot
from schemas.cart_move import MAX_THEN, CartMoveFeedback, CartMoveGoal, CartMoveResult
from schemas.codes import CartCommand, CartReturn, GoalStatus
from schemas.geometry import Header, Point, Pose, PoseStamped, Quaternion
from schemas.sim import SpawnModel
from schemas.trajectory import JointState
from services.cart_move.kinematics import arm_kinematics

pytestmark = pytest.mark.slow

DOWN = Quaternion(0.0, 1.0, 0.0, 0.0)  # gripper z pointing down


@pytest.fixture(scope="module", params=["ur10", "baxter"])
def fleet(request: pytest.FixtureRequest) -> FleetHandle:
    return shared_fleet(request.param)


@pytest.fixture
def arm(fleet: FleetHandle) -> ArmMotionCommander:
    fleet.reset_world()
    return ArmMotionCommander(fleet.session, fleet.name)


def stamped(
    x: float, y: float, z: float, frame: str = "system_ref_frame", q: Quaternion = DOWN
) -> PoseStamped:
    return PoseStamped(Pose(Point(x, y, z), q), Header(frame))


def raw(fleet: FleetHandle) -> ActionClient[Any, CartMoveResult]:
    return ActionClient(
        fleet.session, f"grabber/{fleet.name}/cart_move", CartMoveResult, CartMoveFeedback
    )


def test_queries(fleet: FleetHandle, arm: ArmMotionCommander) -> None:
    assert arm.send(CartMoveGoal(CartCommand.ARM_TEST_MODE)).return_code == 0
    q = arm.get_q_data()
    assert q == pytest.approx(load_robot(fleet.name).arm.waiting_pose, abs=0.01)
    pose = arm.get_tool_pose()
    expected = arm_kinematics(fleet.name).fk(np.array(q))
    assert pose.pose.position.as_list() == pytest.approx(expected[:3, 3].tolist(), abs=1e-4)
    base = {"ur10": ("base_link", 0.852), "baxter": ("torso", 0.91)}[fleet.name]
    in_base = arm.get_tool_pose(base[0])
    assert in_base.header.frame_id == base[0]
    assert in_base.pose.position.z == pytest.approx(pose.pose.position.z - base[1], abs=1e-4)


def test_joint_move_then_straight_descent_stays_on_the_line(
    fleet: FleetHandle, arm: ArmMotionCommander
) -> None:
    above = stamped(0.6, -0.25, 1.0)
    move = arm.plan_jspace_path_current_to_cart_gripper_pose(above)
    assert move.computed_arrival_time > 0
    arm.execute_planned_path(move.plan_id)
    reached = arm.get_tool_pose()
    assert reached.pose.position.as_list() == pytest.approx([0.6, -0.25, 1.0], abs=1e-3)
    # a quarter speed: at --rate max the executor publishes at most 250 states per wall second,
    # and a full-speed 0.6 s descent lasts only ~40 ms of wall time
    descent = arm.plan_path_current_to_goal_dp_xyz([0.0, 0.0, -0.1], speed_factor=0.25)
    messages: list[JointState] = []
    recorder = joint_states(fleet.session, fleet.name, messages.append)
    try:
        arm.execute_planned_path(descent.plan_id)
        recorder.wait(5.0)  # one published after the motion ended
    finally:
        recorder.close()
    kin = arm_kinematics(fleet.name)
    n = len(kin.joint_names)
    points = np.array([kin.fk(np.array(m.position[:n]))[:3, 3] for m in messages])
    start, end = np.array([0.6, -0.25, 1.0]), np.array([0.6, -0.25, 0.9])
    direction = (end - start) / np.linalg.norm(end - start)
    offsets = points - start
    off_line = np.linalg.norm(offsets - np.outer(offsets @ direction, direction), axis=1)
    along = (offsets @ direction) / np.linalg.norm(end - start)
    assert np.count_nonzero((along > 0.2) & (along < 0.8)) >= 3, "too few samples mid-line"
    assert off_line.max() < 0.002, off_line.max()
    assert points[-1] == pytest.approx(end, abs=1e-3)


def test_sequence_planned_before_moving(fleet: FleetHandle, arm: ArmMotionCommander) -> None:
    first = arm.plan_jspace_path_current_to_cart_gripper_pose(stamped(0.55, -0.3, 1.0))
    second = arm.plan_path_current_to_goal_gripper_pose(
        stamped(0.55, -0.3, 0.92), q_start=first.q_arm
    )
    third = arm.plan_move_to_waiting_pose(q_start=second.q_arm)
    for plan in (first, second, third):
        arm.execute_planned_path(plan.plan_id)
    assert arm.get_q_data() == pytest.approx(load_robot(fleet.name).arm.waiting_pose, abs=0.01)


def test_a_chain_of_plans_runs_as_one_trajectory(
    fleet: FleetHandle, arm: ArmMotionCommander
) -> None:
    """``"a+b"`` runs plan a then plan b in one execution (one result, no hand-off between
    them); plans that do not join, or an unknown one in the chain, are refused and nothing
    moves."""
    first = arm.plan_jspace_path_current_to_cart_gripper_pose(stamped(0.55, -0.3, 1.0))
    second = arm.plan_path_current_to_goal_gripper_pose(
        stamped(0.55, -0.3, 0.92), q_start=first.q_arm
    )
    q_before = arm.get_q_data()
    with pytest.raises(MotionFailed, match=r"starts .* rad away from the end of"):
        arm.execute_planned_path(f"{second.plan_id}+{first.plan_id}")
    with pytest.raises(MotionFailed, match="no plan 'nope'"):
        arm.execute_planned_path(f"{first.plan_id}+nope")
    with pytest.raises(MotionFailed, match="has an empty plan id"):
        arm.execute_planned_path(f"{first.plan_id}+")
    assert arm.get_q_data() == pytest.approx(q_before, abs=1e-3)
    done = arm.execute_planned_path(f"{first.plan_id}+{second.plan_id}")
    assert done.plan_id == f"{first.plan_id}+{second.plan_id}"
    total = first.computed_arrival_time + second.computed_arrival_time
    assert done.computed_arrival_time == pytest.approx(total)
    assert done.q_arm == pytest.approx(second.q_arm, abs=0.01)
    assert arm.get_tool_pose().pose.position.as_list() == pytest.approx(
        [0.55, -0.3, 0.92], abs=1e-3
    )
    back = arm.plan_move_to_waiting_pose()
    arm.execute_planned_path(back.plan_id)


def chain(*goals: CartMoveGoal) -> CartMoveGoal:
    """One request planning ``goals`` one from the other's end (``then``)."""
    return msgspec.structs.replace(goals[0], then=list(goals[1:]))


def test_a_task_planned_in_one_request(fleet: FleetHandle, arm: ArmMotionCommander) -> None:
    """``then`` plans the motions of a task in one request, each from the end of the one
    before: the result lists them and its plan id runs them as one chain; a motion that fails
    ends the chain with its code and the motions before it; bad chains are refused."""
    above, down = stamped(0.55, -0.3, 1.0), stamped(0.55, -0.3, 0.92)
    joint = CartMoveGoal(CartCommand.PLAN_JSPACE_PATH_CURRENT_TO_CART_GRIPPER_POSE, above)
    line = CartMoveGoal(CartCommand.PLAN_PATH_CURRENT_TO_GOAL_GRIPPER_POSE, down)
    back = CartMoveGoal(CartCommand.PLAN_PATH_CURRENT_TO_GOAL_GRIPPER_POSE, above)
    task = arm.send(chain(joint, line, back))
    assert [p.return_code for p in task.plans] == [0, 0, 0]
    assert task.plan_id == "+".join(p.plan_id for p in task.plans)
    assert task.computed_arrival_time == pytest.approx(
        sum(p.computed_arrival_time for p in task.plans)
    )
    assert task.q_arm == task.plans[-1].q_arm
    # the same motions planned one request each, chained by q_start, end alike
    first = arm.plan_jspace_path_current_to_cart_gripper_pose(above)
    second = arm.plan_path_current_to_goal_gripper_pose(down, q_start=first.q_arm)
    assert task.plans[0].q_arm == pytest.approx(first.q_arm, abs=1e-9)
    assert task.plans[1].q_arm == pytest.approx(second.q_arm, abs=1e-9)
    c = raw(fleet)
    through_table = CartMoveGoal(CartCommand.PLAN_PATH_CURRENT_TO_GOAL_DP_XYZ, arm_dp=[0, 0, -0.4])
    failed = c.run(chain(joint, through_table, back), timeout=30).result
    assert failed.return_code == CartReturn.PATH_NOT_VALID
    assert "motion 2 of 3" in failed.message and "table" in failed.message
    assert len(failed.plans) == 1 and failed.plans[0].return_code == 0
    refusals = [
        (chain(joint, CartMoveGoal(CartCommand.GET_Q_DATA)), "not a planning command"),
        (chain(joint, msgspec.structs.replace(line, q_start=first.q_arm)), "leave its q_start"),
        (chain(CartMoveGoal(CartCommand.EXECUTE_PLANNED_PATH), line), "then chains planning"),
        (chain(joint, stamped_line(0.55, -0.3, 0.92, "nowhere")), "motion 2 of 2"),
    ]
    for goal, message in refusals:
        result = c.run(goal, timeout=30).result
        assert result.return_code != CartReturn.SUCCESS and message in result.message, result
    with pytest.raises(ServiceError, match="length") as err:  # at most MAX_THEN chained
        c.send_goal(chain(joint, *[line] * (MAX_THEN + 1)))
    assert err.value.code == "invalid_request"
    q_before = arm.get_q_data()
    done = arm.execute_planned_path(task.plan_id)  # nothing moved before: the chain runs
    assert done.q_arm == pytest.approx(task.q_arm, abs=0.01)
    assert q_before != pytest.approx(done.q_arm, abs=0.01)
    arm.execute_planned_path(arm.plan_move_to_waiting_pose().plan_id)


def stamped_line(x: float, y: float, z: float, frame: str) -> CartMoveGoal:
    return CartMoveGoal(CartCommand.PLAN_PATH_CURRENT_TO_GOAL_GRIPPER_POSE, stamped(x, y, z, frame))


def test_a_model_spawned_between_two_requests_is_checked(
    fleet: FleetHandle, arm: ArmMotionCommander
) -> None:
    """Every planning request checks against the world as it is then: a box spawned across a
    descent planned a moment before makes the same request (one or several motions) fail,
    naming the box; deleted, the descent plans again."""
    above = CartMoveGoal(
        CartCommand.PLAN_JSPACE_PATH_CURRENT_TO_CART_GRIPPER_POSE, stamped(0.6, -0.25, 1.0)
    )
    down = CartMoveGoal(CartCommand.PLAN_PATH_CURRENT_TO_GOAL_DP_XYZ, arm_dp=[0.0, 0.0, -0.1])
    free = arm.send(chain(above, down))
    alone = msgspec.structs.replace(down, q_start=free.plans[0].q_arm)
    assert arm.send(alone).return_code == 0
    sim = SimClient(fleet.session, fleet.name)
    lid = SpawnModel("lid", "box", [0.2, 0.2, 0.02], 0.0, tf.yaw_pose(0.6, -0.25, 0.94, 0.0))
    sim.spawn_model(lid)  # wider than the open fingers: the descent cannot straddle it
    try:
        c = raw(fleet)
        for goal in (chain(above, down), alone):
            blocked = c.run(goal, timeout=30).result
            assert blocked.return_code == CartReturn.PATH_NOT_VALID, blocked
            assert "lid" in blocked.message, blocked.message
    finally:
        sim.delete_model("lid")
    assert arm.send(chain(above, down)).return_code == 0


def test_speed_factor_and_time_rescale(fleet: FleetHandle, arm: ArmMotionCommander) -> None:
    target = stamped(0.6, -0.1, 1.0)
    full = arm.plan_jspace_path_current_to_cart_gripper_pose(target)
    half = arm.plan_jspace_path_current_to_cart_gripper_pose(target, speed_factor=0.5)
    assert half.computed_arrival_time == pytest.approx(2 * full.computed_arrival_time, rel=0.01)
    stretched = arm.time_rescale_planned_trajectory(2.0, full.plan_id)
    assert stretched.plan_id == full.plan_id
    assert stretched.computed_arrival_time == pytest.approx(
        2 * full.computed_arrival_time, rel=0.01
    )
    q = load_robot(fleet.name).arm.waiting_pose
    joint = arm.plan_jspace_path_current_to_qgoal([v - 0.1 for v in q])
    assert joint.q_arm == pytest.approx([v - 0.1 for v in q], abs=1e-6)


def test_unreachable_and_colliding_goals_move_nothing(
    fleet: FleetHandle, arm: ArmMotionCommander
) -> None:
    before = arm.get_q_data()
    with pytest.raises(MotionFailed) as err:
        arm.plan_jspace_path_current_to_cart_gripper_pose(stamped(3.0, 0.0, 1.0))
    assert err.value.code == CartReturn.PATH_NOT_VALID and "IK" in err.value.message
    with pytest.raises(MotionFailed) as err:  # the gripper inside the table top
        arm.plan_jspace_path_current_to_cart_gripper_pose(stamped(0.7, -0.2, 0.74))
    assert err.value.code == CartReturn.PATH_NOT_VALID and "table" in err.value.message
    above = arm.plan_jspace_path_current_to_cart_gripper_pose(stamped(0.65, -0.2, 0.95))
    with pytest.raises(MotionFailed) as err:  # a straight line through the table
        arm.plan_path_current_to_goal_dp_xyz([0.0, 0.0, -0.3], q_start=above.q_arm)
    assert "table" in err.value.message
    joints = joint_states(fleet.session, fleet.name)
    try:
        later = joints_after(joints, 0.1).position[: len(before)]
    finally:
        joints.close()
    assert later == pytest.approx(before, abs=1e-4)


def test_tool_pose_is_answered_while_moving(fleet: FleetHandle, arm: ArmMotionCommander) -> None:
    slow = arm.plan_jspace_path_current_to_cart_gripper_pose(
        stamped(0.6, -0.2, 1.0), speed_factor=0.05
    )
    c = raw(fleet)
    goal = c.send_goal(CartMoveGoal(CartCommand.EXECUTE_PLANNED_PATH, plan_id=slow.plan_id))
    with pytest.raises(GoalRejectedError, match="busy"):
        c.send_goal(CartMoveGoal(CartCommand.EXECUTE_PLANNED_PATH, plan_id=slow.plan_id))
    started = time.monotonic()
    pose = arm.get_tool_pose()
    assert time.monotonic() - started < 0.5
    assert pose.pose.position.z > 0.5
    again = arm.plan_move_to_waiting_pose()  # planning is answered while moving too
    assert again.computed_arrival_time >= 0
    goal.cancel()
    outcome = goal.result(timeout=30)
    assert outcome.status == GoalStatus.CANCELED


def test_bad_input(fleet: FleetHandle, arm: ArmMotionCommander) -> None:
    c = raw(fleet)
    outcome = c.run(CartMoveGoal(33), timeout=30)
    assert outcome.status == GoalStatus.ABORTED
    assert outcome.result.return_code == CartReturn.COMMAND_CODE_NOT_RECOGNIZED
    with pytest.raises(MotionFailed, match="frame 'nowhere'"):
        arm.plan_jspace_path_current_to_cart_gripper_pose(stamped(0.6, -0.2, 1.0, "nowhere"))
    with pytest.raises(MotionFailed, match="q_goal has 2 values"):
        arm.plan_jspace_path_current_to_qgoal([0.0, 0.0])
    with pytest.raises(MotionFailed, match="no plan 'nope'"):
        arm.execute_planned_path("nope")
    with pytest.raises(MotionFailed, match="des_pose_gripper is required"):
        arm.send(CartMoveGoal(CartCommand.PLAN_PATH_CURRENT_TO_GOAL_GRIPPER_POSE))
    goal = {
        "command_code": 21,
        "des_pose_gripper": {
            "pose": {
                "position": {"x": 0.6, "y": -0.2, "z": 1.0},
                "orientation": {"x": 0.0, "y": 0.5, "z": 0.0, "w": 0.0},
            }
        },
    }
    with pytest.raises(ServiceError, match="quaternion norm") as err:
        c.send_goal(goal)
    assert err.value.code == "invalid_request"
    goal["des_pose_gripper"]["pose"]["position"]["x"] = float("nan")  # type: ignore[index]
    with pytest.raises(ServiceError):
        c.send_goal(goal)
    # a quaternion within 0.01 of unit is normalised and used
    near = stamped(0.6, -0.2, 1.0, q=Quaternion(0.0, 1.004, 0.0, 0.0))
    assert arm.plan_jspace_path_current_to_cart_gripper_pose(near).return_code == 0


def test_cli_acceptance(fleet: FleetHandle, arm: ArmMotionCommander) -> None:
    key = f"grabber/{fleet.name}/cart_move"
    arm.plan_jspace_path_current_to_cart_gripper_pose(stamped(0.6, -0.2, 1.0))
    arm.execute_planned_path()
    out = run_cli(fleet, "action", "send-goal", key, '{"command_code": 20}', "--feedback")
    assert out.returncode == 0 and "SUCCEEDED" in out.stdout, out.stdout + out.stderr
    out = run_cli(fleet, "action", "send-goal", key, '{"command_code": 100}', "--feedback")
    assert out.returncode == 0 and "feedback" in out.stdout, out.stdout + out.stderr
    out = run_cli(fleet, "action", "send-goal", key, '{"command_code": 5}', "--json")
    assert out.returncode == 0, out.stderr
    assert '"current_pose_gripper"' in out.stdout

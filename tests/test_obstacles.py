"""Process level, both fleets: planning around obstacles in the world ``cafe_table_posts``.

Each fleet starts with ``--world cafe_table_posts`` (every service loads it): two gates of posts
and crossbars around the block block the direct approach of every IK solution (checked in
tests/test_detour.py and by the world file's own numbers), so cart_move plans around them. The
gate parts have mass: the test reads their poses back from the simulator to see that nothing
touched them. Spawned models are obstacles too; an enclosed goal fails within its budget.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import numpy as np
import pytest
from conftest import FleetHandle

from objectgrabber import transforms as tf
from objectgrabber.bus.action import ActionClient
from objectgrabber.sdk import ObjectGrabber, SimClient, object_pose
from objectgrabber.sdk.arm import ArmMotionCommander
from schemas.cart_move import CartMoveFeedback, CartMoveGoal, CartMoveResult
from schemas.codes import CartCommand, CartReturn
from schemas.geometry import Header, Point, Pose, PoseStamped, Quaternion
from schemas.sim import SpawnModel

pytestmark = pytest.mark.slow

WORLD = "cafe_table_posts"
PICK = object_pose(0.5, -0.35, 0.7921, yaw=2.0011)
PLACE = object_pose(0.5, -0.35, 0.7921, yaw=math.pi)
#: Object frame in the gripper frame (vacuum on the top face, jaws at the centre) [m].
GRIP_OFFSET = {"ur10": 0.0175, "baxter": 0.0}


@pytest.fixture(scope="module", params=["ur10", "baxter"])
def fleet(request: pytest.FixtureRequest) -> Iterator[FleetHandle]:
    from compose.testing import Fleet

    started = Fleet(
        request.param,
        name=f"{request.param}_posts",
        overrides={"executor.rate": "max"},
        extra_args=["--world", WORLD],
        ready_timeout=120.0,
    ).start()
    handle = FleetHandle(started)
    yield handle
    handle.close()


def gates(sim: SimClient) -> dict[str, np.ndarray]:
    """The gate parts' poses (4×4 world)."""
    return {p.model_name: tf.from_pose(p.pose) for p in sim.model_parts() if "gate" in p.model_name}


def approach(robot: str) -> PoseStamped:
    """The gripper 0.1 m above its grasp pose on the block at PICK."""
    grip = tf.make((0.0, 0.0, GRIP_OFFSET[robot]), (0.0, 1.0, 0.0, 0.0))
    t = tf.from_pose(PICK.pose) @ tf.inverse(grip) @ tf.make((0.0, 0.0, -0.1))
    return PoseStamped(tf.to_pose(t), Header("system_ref_frame"))


def cart(fleet: FleetHandle, goal: CartMoveGoal) -> tuple[int, str, float]:
    """Send one cart_move goal; its return code, message and wall-clock time [s]."""
    started = time.monotonic()
    client: ActionClient[CartMoveGoal, CartMoveResult] = ActionClient(
        fleet.session, f"grabber/{fleet.name}/cart_move", CartMoveResult, CartMoveFeedback
    )
    outcome = client.run(goal, timeout=60.0)
    return outcome.result.return_code, outcome.result.message, time.monotonic() - started


def test_every_service_loads_the_fleets_world(fleet: FleetHandle) -> None:
    sim = SimClient(fleet.session, fleet.name)
    sim.reset()
    assert len(gates(sim)) == 6
    robot = fleet.name.split("_")[0]
    # cart_move knows the gates: the approach from the waiting pose goes around them
    code, message, _ = cart(
        fleet,
        CartMoveGoal(
            int(CartCommand.PLAN_JSPACE_PATH_CURRENT_TO_CART_GRIPPER_POSE),
            des_pose_gripper=approach(robot),
        ),
    )
    assert code == CartReturn.SUCCESS, message
    assert "planned by RRTConnect" in message


def test_grab_and_drop_off_around_the_gates_without_touching_them(fleet: FleetHandle) -> None:
    sim = SimClient(fleet.session, fleet.name)
    sim.reset()
    before = gates(sim)
    grabber = ObjectGrabber(fleet.session, fleet.name)
    grabber.move_to_waiting_pose()
    grabber.grab(1000, PICK)
    grabber.dropoff(1000, PLACE)
    grabber.move_to_waiting_pose()
    block = tf.from_pose(sim.get_model_state("toy_block"))
    goal = tf.from_pose(PLACE.pose)
    assert np.linalg.norm(block[:2, 3] - goal[:2, 3]) < 0.005
    assert tf.rotation_error(block, goal) < math.radians(3.0)
    after = gates(sim)
    for name, pose in before.items():
        moved = float(np.linalg.norm(after[name][:3, 3] - pose[:3, 3]))
        assert moved < 1e-3, f"{name} moved {moved * 1e3:.2f} mm: the arm touched it"
        assert tf.rotation_error(after[name], pose) < 0.01, f"{name} turned"


def test_a_spawned_model_is_an_obstacle_and_lines_stay_straight(fleet: FleetHandle) -> None:
    sim = SimClient(fleet.session, fleet.name)
    sim.reset()
    arm = ArmMotionCommander(fleet.session, fleet.name)
    tool = arm.get_tool_pose().pose.position
    beside = Pose(Point(tool.x, tool.y + 0.16, tool.z), Quaternion(0.0, 0.0, 0.0, 1.0))
    sim.spawn_model(SpawnModel("crate", "box", [0.1, 0.1, 0.1], 0.0, beside))
    try:
        code, message, _ = cart(
            fleet,
            CartMoveGoal(int(CartCommand.PLAN_PATH_CURRENT_TO_GOAL_DP_XYZ), arm_dp=[0, 0.2, 0]),
        )
        assert code == CartReturn.PATH_NOT_VALID
        assert "crate" in message
    finally:
        sim.delete_model("crate")
    code, message, _ = cart(
        fleet, CartMoveGoal(int(CartCommand.PLAN_PATH_CURRENT_TO_GOAL_DP_XYZ), arm_dp=[0, 0.2, 0])
    )
    assert code == CartReturn.SUCCESS, message


def test_an_enclosed_goal_fails_within_the_budget(fleet: FleetHandle) -> None:
    sim = SimClient(fleet.session, fleet.name)
    sim.reset()
    robot = fleet.name.split("_")[0]
    goal = approach(robot)
    # a hollow box around the approach pose encloses it: refused within the budget
    p = goal.pose.position
    walls = [
        ("lid", [0.3, 0.3, 0.02], (0.0, 0.0, 0.13)),
        ("wall_x0", [0.02, 0.3, 0.24], (-0.14, 0.0, 0.0)),
        ("wall_x1", [0.02, 0.3, 0.24], (0.14, 0.0, 0.0)),
        ("wall_y0", [0.26, 0.02, 0.24], (0.0, -0.14, 0.0)),
        ("wall_y1", [0.26, 0.02, 0.24], (0.0, 0.14, 0.0)),
    ]
    for name, size, (dx, dy, dz) in walls:
        pose = Pose(Point(p.x + dx, p.y + dy, p.z + dz), Quaternion(0.0, 0.0, 0.0, 1.0))
        sim.spawn_model(SpawnModel(name, "box", size, 0.0, pose))
    try:
        code, message, took = cart(
            fleet,
            CartMoveGoal(
                int(CartCommand.PLAN_JSPACE_PATH_CURRENT_TO_CART_GRIPPER_POSE),
                des_pose_gripper=goal,
                planning_budget=1.0,
            ),
        )
        assert code in (CartReturn.PATH_NOT_VALID, CartReturn.NOT_FINISHED_BEFORE_TIMEOUT)
        assert "obstacles" in message
        assert took < 1.0 + 2.0
    finally:
        for name, _, _ in walls:
            sim.delete_model(name)

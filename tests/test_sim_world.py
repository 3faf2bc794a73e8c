"""The executor's PyBullet world: loading, models, trajectories, cancel, reset, gripper hardware.

One world per robot for the whole module (loading Baxter takes ~1.3 s); every test starts with
``reset()``. Every loop is bounded in simulated time.
"""

from __future__ import annotations

import itertools
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import wait_until
from scipy.spatial.transform import Rotation

from schemas.codes import GoalStatus, TrajectoryError
from schemas.geometry import Point, Pose, Quaternion
from schemas.trajectory import FollowJointTrajectoryResult, JointTrajectory, TrajectoryPoint
from services.executor.errors import (
    ArmBusyError,
    InvalidJointsError,
    InvalidModelError,
    InvalidTrajectoryError,
    ModelExistsError,
    ModelOverlapError,
    NoSuchHardwareError,
    ProtectedModelError,
    UnknownModelError,
)
from services.executor.sim_loop import REST_STATE_PERIOD, STATE_PERIOD, SimLoop
from services.executor.trajectory_follower import TrajectoryExecution
from services.executor.world import SimWorld

ROOT = Path(__file__).resolve().parents[1]
BLOCK_REST = (0.5, -0.35, 0.7925)
BLOCK_YAW = 2.0011
TOOL = "generic_gripper_frame"


@pytest.fixture(scope="module", params=["ur10", "baxter"])
def loaded(request: pytest.FixtureRequest):
    world = SimWorld(request.param)
    yield world
    world.close()


@pytest.fixture
def world(loaded: SimWorld) -> SimWorld:
    loaded.reset()
    loaded.step(24)
    return loaded


# ---------------------------------------------------------------------------- helpers
def quintic(names: list[str], q0, q1, duration: float, n: int = 20) -> JointTrajectory:
    """Rest-to-rest quintic from q0 to q1 [rad] in ``duration`` [s], ``n`` + 1 timed points."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    points = []
    for k in range(n + 1):
        s = k / n
        b = 10 * s**3 - 15 * s**4 + 6 * s**5
        db = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
        ddb = (60 * s - 180 * s**2 + 120 * s**3) / duration**2
        points.append(
            TrajectoryPoint(
                positions=(q0 + (q1 - q0) * b).tolist(),
                velocities=((q1 - q0) * db).tolist(),
                accelerations=((q1 - q0) * ddb).tolist(),
                time_from_start=s * duration,
            )
        )
    return JointTrajectory(joint_names=names, points=points)


def run(world: SimWorld, trajectory: JointTrajectory, slack: float = 2.0) -> TrajectoryExecution:
    """Follow ``trajectory`` to its end (bounded by its duration + ``slack`` [s])."""
    execution = world.follow_trajectory(trajectory)
    duration = trajectory.points[-1].time_from_start
    assert world.step_until(lambda: execution.done, duration + slack)
    return execution


def nudged(world: SimWorld, delta: float) -> np.ndarray:
    """The current joints moved by ``delta`` [rad] each, toward the side with room to spare."""
    q = np.array(world.arm_positions())
    up = q + delta <= world.robot.limits.upper - 0.05
    return np.where(up, q + delta, q - delta)


def move_to(world: SimWorld, q, duration: float = 2.0) -> TrajectoryExecution:
    return run(world, quintic(world.arm_joints, world.arm_positions(), q, duration))


def ik(world: SimWorld, position, quaternion) -> np.ndarray:
    """Arm joints putting the tool frame at ``position`` / ``quaternion`` (PyBullet's IK, seeded
    from the current joints; the joint states are restored afterwards)."""
    c, robot = world.client, world.robot
    movable = [
        j for j in range(c.getNumJoints(robot.body)) if c.getJointInfo(robot.body, j)[2] != 4
    ]
    saved = [c.getJointState(robot.body, j)[:2] for j in movable]
    lower = [c.getJointInfo(robot.body, j)[8] for j in movable]
    upper = [c.getJointInfo(robot.body, j)[9] for j in movable]
    link = robot.link(TOOL)
    for _ in range(5):
        solution = c.calculateInverseKinematics(
            robot.body,
            link,
            list(position),
            list(quaternion),
            lowerLimits=lower,
            upperLimits=upper,
            jointRanges=[u - lo for lo, u in zip(lower, upper, strict=True)],
            restPoses=[c.getJointState(robot.body, j)[0] for j in movable],
            maxNumIterations=200,
            residualThreshold=1e-7,
        )
        for j, value in zip(movable, solution, strict=True):
            c.resetJointState(robot.body, j, value)
    reached = np.array(c.getLinkState(robot.body, link, computeForwardKinematics=True)[4])
    for j, (q, v) in zip(movable, saved, strict=True):
        c.resetJointState(robot.body, j, q, v)
    assert np.linalg.norm(reached - position) < 1e-4, "IK did not converge"
    return np.array([solution[movable.index(j)] for j in robot.arm_joints])


def tool_target(world: SimWorld, model: str, offset_z: float, above: float) -> tuple:
    """Tool pose over ``model`` from above: tool z down, tool x against the model's x; the model
    origin is ``offset_z`` along the tool z, the tool ``above`` [m] higher still."""
    pose = world.get_model_state(model)
    r_obj = Rotation.from_quat(pose.orientation.as_list())
    r_tool = r_obj * Rotation.from_quat([0.0, 1.0, 0.0, 0.0]).inv()
    position = np.array(pose.position.as_list()) - r_tool.apply([0.0, 0.0, offset_z])
    return position + np.array([0.0, 0.0, above]), r_tool.as_quat()


def grasp_offset(world: SimWorld) -> float:
    """Where the block's origin is along the tool z at the grasp: its top face (vacuum) or its
    centre (fingers)."""
    return 0.0175 if world.vacuum is not None else 0.0


def pick_block(world: SimWorld) -> None:
    """Approach, grasp (vacuum on / fingers closed) and lift the toy block by 0.1 m."""
    offset = grasp_offset(world)
    approach = ik(world, *tool_target(world, "toy_block", offset, 0.1))
    assert move_to(world, approach, 2.5).status == GoalStatus.SUCCEEDED
    hover = 0.002 if world.vacuum is not None else 0.0
    grasp = ik(world, *tool_target(world, "toy_block", offset, hover))
    assert move_to(world, grasp, 1.5).status == GoalStatus.SUCCEEDED
    if world.vacuum is not None:
        assert world.set_vacuum(True).holding == "toy_block"
    else:
        world.set_fingers(0.0, 20.0)
        assert world.step_until(lambda: world.fingers_state().stalled, 1.0)
    assert move_to(world, approach, 1.5).status == GoalStatus.SUCCEEDED


def result_of(execution: TrajectoryExecution) -> FollowJointTrajectoryResult:
    assert execution.result is not None, "the execution has not ended"
    return execution.result


def block_position(world: SimWorld) -> np.ndarray:
    return np.array(world.get_model_state("toy_block").position.as_list())


def yaw_of(pose: Pose) -> float:
    return float(Rotation.from_quat(pose.orientation.as_list()).as_euler("xyz")[2])


def pose(x: float, y: float, z: float, yaw: float = 0.0) -> Pose:
    qx, qy, qz, qw = Rotation.from_euler("z", yaw).as_quat()
    return Pose(position=Point(x=x, y=y, z=z), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))


# ---------------------------------------------------------------------------- loading, models
def test_block_rests_on_table_and_arm_waits(world: SimWorld) -> None:
    world.step(240)
    assert world.list_models() == [world.robot_name, "table", "toy_block"]
    block = world.get_model_state("toy_block")
    assert block_position(world) == pytest.approx(BLOCK_REST, abs=1e-3)
    assert block.position.z == pytest.approx(0.7925, abs=2e-4)
    assert yaw_of(block) == pytest.approx(BLOCK_YAW, abs=1e-3)
    assert world.arm_positions() == pytest.approx(world.spec.arm.waiting_pose, abs=1e-3)
    base = world.get_model_state(world.robot_name).position.as_list()
    assert base == pytest.approx(world.spec.base.xyz, abs=1e-6)
    assert world.get_model_state("table").position.as_list() == pytest.approx([0.85, 0.0, 0.0])


def test_joint_state_and_clock(world: SimWorld) -> None:
    t0 = world.sim_time
    assert world.step(240) == pytest.approx(t0 + 1.0)
    state = world.joint_state()
    assert state.stamp == pytest.approx(world.sim_time)
    fingers = list(getattr(world.spec.gripper_hardware, "joints", []))
    assert state.name == world.arm_joints + fingers
    assert len(state.position) == len(state.velocity) == len(state.name)


def test_unknown_model_lists_the_known_ones(world: SimWorld) -> None:
    for call in (
        lambda: world.get_model_state("teapot"),
        lambda: world.set_model_state("teapot", pose(0, 0, 1)),
        lambda: world.delete_model("teapot"),
    ):
        with pytest.raises(UnknownModelError) as info:
            call()
        for name in ("teapot", world.robot_name, "table", "toy_block"):
            assert name in str(info.value)


def test_robot_is_protected_and_names_are_unique(world: SimWorld) -> None:
    with pytest.raises(ProtectedModelError):
        world.delete_model(world.robot_name)
    with pytest.raises(ProtectedModelError):
        world.set_model_state(world.robot_name, pose(0, 0, 0))
    with pytest.raises(ModelExistsError, match="toy_block"):
        world.spawn_model("toy_block", "box", [0.1, 0.1, 0.1], 1.0, pose(0.7, 0.2, 0.9))
    with pytest.raises(InvalidModelError, match="diameter, height"):
        world.spawn_model("can", "cylinder", [0.06, 0.12, 0.1], 0.3, pose(0.7, 0.2, 0.9))


def test_set_spawn_delete(world: SimWorld) -> None:
    world.set_model_state("toy_block", pose(0.7, 0.1, 0.7925, 0.5))
    world.spawn_model("can", "cylinder", [0.066, 0.12], 0.35, pose(0.9, 0.2, 0.836))
    world.step(120)
    assert block_position(world) == pytest.approx([0.7, 0.1, 0.7925], abs=1e-3)
    assert yaw_of(world.get_model_state("toy_block")) == pytest.approx(0.5, abs=1e-3)
    assert world.get_model_state("can").position.z == pytest.approx(0.775 + 0.06, abs=1e-3)
    assert "can" in world.list_models()
    world.delete_model("can")
    assert "can" not in world.list_models()


def test_spawning_the_same_model_again_does_not_grow_memory(world: SimWorld) -> None:
    """PyBullet never frees a shape; the world reuses identical ones, so 1,500 spawns and
    deletes of one box keep ≈ 1 KB each (≈ 5 KB each before, 7 MB in all)."""

    def rss_mb() -> float:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6

    for _ in range(100):  # warm up allocators
        world.spawn_model("crate", "box", [0.1, 0.1, 0.1], 1.0, pose(-1.0, -1.0, 0.05))
        world.delete_model("crate")
    before = rss_mb()
    for _ in range(1500):
        world.spawn_model("crate", "box", [0.1, 0.1, 0.1], 1.0, pose(-1.0, -1.0, 0.05))
        world.delete_model("crate")
    assert rss_mb() - before < 4.0


def test_model_parts_list_every_shape_at_its_live_pose(world: SimWorld) -> None:
    world.spawn_model("post", "cylinder", [0.04, 0.3], 2.0, pose(0.9, 0.3, 0.925))
    parts = {part.model_name: part for part in world.model_parts()}
    assert set(parts) == {"table/top", "table/column", "table/foot", "toy_block", "post"}
    top = parts["table/top"]
    assert (top.shape, top.size, top.mass) == ("box", [0.913, 0.913, 0.03], 0.0)
    assert top.pose.position.as_list() == pytest.approx([0.85, 0.0, 0.76])
    assert parts["post"].size == [0.04, 0.3] and parts["post"].mass == 2.0
    assert parts["toy_block"].pose.position.as_list() == pytest.approx(BLOCK_REST, abs=1e-3)
    world.delete_model("post")


def test_a_spawn_sinking_into_another_body_is_refused(world: SimWorld) -> None:
    # 5 mm into the table top, and through the arm at its waiting pose: refused
    with pytest.raises(ModelOverlapError, match=r"5\.0 mm into 'table'"):
        world.spawn_model("slab", "box", [0.2, 0.2, 0.05], 1.0, pose(0.9, 0.2, 0.795))
    tool = world.link_pose(TOOL).position
    with pytest.raises(ModelOverlapError, match=world.robot_name):
        world.spawn_model("ball", "box", [0.1, 0.1, 0.1], 1.0, pose(tool.x, tool.y, tool.z))
    assert "slab" not in world.list_models() and "ball" not in world.list_models()
    # resting on the top (touching) is allowed
    world.spawn_model("slab", "box", [0.2, 0.2, 0.05], 1.0, pose(0.9, 0.2, 0.8))
    world.delete_model("slab")


def test_reset_restores_the_world(world: SimWorld) -> None:
    world.set_model_state("toy_block", pose(0.8, 0.2, 1.0))
    world.spawn_model("crate", "box", [0.1, 0.1, 0.1], 1.0, pose(0.9, -0.2, 0.83))
    world.delete_model("table")
    q1 = nudged(world, 0.3)
    execution = world.follow_trajectory(quintic(world.arm_joints, world.arm_positions(), q1, 2.0))
    world.step(240)  # the block and the crate fall, the arm is on its way
    if world.fingers is not None:
        world.set_fingers(0.02)
    moving = world.joint_state()  # (read once per step: not served stale after the reset)
    world.reset()
    n = len(world.arm_joints)
    assert world.joint_state().position[:n] == pytest.approx(world.spec.arm.waiting_pose, abs=1e-9)
    assert world.joint_state().position[:n] != pytest.approx(moving.position[:n], abs=1e-3)
    assert execution.done and execution.status == GoalStatus.ABORTED
    assert "reset" in result_of(execution).message
    assert world.list_models() == [world.robot_name, "table", "toy_block", "crate"]
    world.step(120)
    assert block_position(world) == pytest.approx(BLOCK_REST, abs=1e-3)
    assert yaw_of(world.get_model_state("toy_block")) == pytest.approx(BLOCK_YAW, abs=1e-3)
    assert world.get_model_state("crate").position.as_list() == pytest.approx(
        [0.9, -0.2, 0.825], abs=2e-3
    )
    assert world.arm_positions() == pytest.approx(world.spec.arm.waiting_pose, abs=1e-3)
    if world.fingers is None:
        assert not world.vacuum_state().enabled
    else:
        assert world.fingers_state().position == pytest.approx(
            world.fingers.hardware.max_gap, abs=1e-4
        )
    world.delete_model("crate")


def test_queries_from_other_threads_while_stepping(world: SimWorld) -> None:
    stop = threading.Event()
    errors: list[BaseException] = []

    def simulate() -> None:
        try:
            while not stop.is_set():
                world.step(4)
        except BaseException as exc:  # reported by the assertion below
            errors.append(exc)

    thread = threading.Thread(target=simulate)
    t0 = world.sim_time
    thread.start()
    try:
        stamps = []
        for _ in range(100):
            stamps.append(world.joint_state().stamp)
            assert world.get_model_state("toy_block").position.z == pytest.approx(0.7925, abs=1e-3)
    finally:
        stop.set()
        thread.join(timeout=10.0)
    assert not thread.is_alive() and not errors
    assert stamps == sorted(stamps) and world.sim_time > t0


def test_coasting_advances_the_clock_only_until_the_world_is_changed(world: SimWorld) -> None:
    revision, t0 = world.revision, world.sim_time
    before = block_position(world)
    assert world.coast(240, revision)
    assert world.sim_time == pytest.approx(t0 + 1.0)
    assert np.array_equal(block_position(world), before)
    lifted = Pose(Point(*BLOCK_REST[:2], BLOCK_REST[2] + 0.1), Quaternion(0.0, 0.0, 0.0, 1.0))
    world.set_model_state("toy_block", lifted)
    assert world.revision != revision
    assert not world.coast(240, revision)  # refused: the world changed
    assert world.sim_time == pytest.approx(t0 + 1.0)


def test_a_loop_at_rest_coasts_and_a_change_wakes_it(world: SimWorld) -> None:
    """A resting world stops taking physics steps while its clock runs on; a block put in the
    air is then stepped again, falls and lands."""
    loop = SimLoop(world, math.inf, lambda: None, lambda: None)
    started = world.sim_time
    loop.start()
    try:
        assert wait_until(
            lambda: world.sim_time > started + 0.5 and not loop_steps_grow(loop), 30.0, 0.005
        )
        t0, steps = world.sim_time, loop.steps
        assert wait_until(lambda: world.sim_time > t0 + 0.1, 10.0, 0.005)
        assert loop.steps == steps  # coasting: no physics steps
        lifted = Pose(Point(*BLOCK_REST[:2], BLOCK_REST[2] + 0.1), Quaternion(0.0, 0.0, 0.0, 1.0))
        world.set_model_state("toy_block", lifted)
        assert wait_until(lambda: block_position(world)[2] < BLOCK_REST[2] + 0.001, 10.0, 0.005)
        assert loop.steps > steps
    finally:
        loop.stop()


def test_a_resting_loop_publishes_slowly_and_a_change_at_once(world: SimWorld) -> None:
    """At rest the state goes out every REST_STATE_PERIOD of wall-clock time with the clock
    running on at the rate; a change is published at the first physics step after it, and the
    motion it starts at the full rate of simulated time."""
    published: list[tuple[float, float, int]] = []  # (wall [s], simulated [s], physics steps)
    loop = SimLoop(
        world,
        1.0,
        lambda: published.append((time.monotonic(), world.sim_time, loop.steps)),
        lambda: None,
    )
    loop.start()
    try:
        assert wait_until(lambda: not loop_steps_grow(loop), 30.0, 0.005)
        steps, n0 = loop.steps, len(published)
        assert wait_until(lambda: len(published) >= n0 + 5, 10.0, 0.005)
        rest = published[n0 : n0 + 5]
        assert all(s == steps for _, _, s in rest)  # coasting
        for (w0, t0, _), (w1, t1, _) in itertools.pairwise(rest):
            assert w1 - w0 >= REST_STATE_PERIOD - 2e-3
            assert t1 - t0 == pytest.approx(w1 - w0, abs=0.05)  # the clock runs at the rate
        lifted = Pose(Point(*BLOCK_REST[:2], BLOCK_REST[2] + 0.1), Quaternion(0.0, 0.0, 0.0, 1.0))
        changed_at = time.monotonic()
        world.set_model_state("toy_block", lifted)
        assert wait_until(lambda: block_position(world)[2] < BLOCK_REST[2] + 0.001, 10.0, 0.005)
        after = [p for p in published if p[0] > changed_at]
        assert after[0][2] == steps + 1  # the first step after the change, at once
        falling = [t for _, t, _ in after[:10]]
        assert max(np.diff(falling)) <= STATE_PERIOD + 2 * world.dt  # the full rate again
    finally:
        loop.stop()


def test_a_flat_out_loop_runs_dispatched_work_between_steps(world: SimWorld) -> None:
    """While the loop runs flat out, dispatched work runs on its thread between two steps; at
    rest, at once on the caller's thread."""
    loop = SimLoop(world, math.inf, lambda: None, lambda: None)
    ran: list[tuple[str, float]] = []
    done = threading.Event()

    def work() -> None:
        ran.append((threading.current_thread().name, world.sim_time))
        done.set()

    loop.start()
    try:
        q0 = np.array(world.arm_positions())
        execution = world.follow_trajectory(quintic(world.arm_joints, q0, nudged(world, 0.3), 3.0))
        assert wait_until(lambda: loop.between_steps.active, 30.0, 0.001)
        loop.dispatch(work)
        assert done.wait(10.0) and ran[-1][0] == "sim-loop"
        assert wait_until(lambda: execution.done and not loop.between_steps.active, 60.0, 0.005)
        done.clear()
        loop.dispatch(work)
        assert done.is_set() and ran[-1][0] == threading.current_thread().name
    finally:
        loop.stop()


def loop_steps_grow(loop: SimLoop, wait: float = 0.1) -> bool:
    """Whether the loop takes physics steps over ``wait`` [s, wall clock]."""
    steps = loop.steps
    time.sleep(wait)
    return loop.steps != steps


def test_snapshot_is_a_png(world: SimWorld) -> None:
    png = world.snapshot(160, 120)
    assert png.startswith(b"\x89PNG\r\n\x1a\n")
    assert int.from_bytes(png[16:20], "big") == 160 and int.from_bytes(png[20:24], "big") == 120


def test_stdout_stays_clean() -> None:
    code = "from services.executor.world import SimWorld; SimWorld('ur10').step(2)"
    done = subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        capture_output=True,
        timeout=60,
        env={"PYTHONPATH": str(ROOT), "PATH": ""},
        check=True,
    )
    assert done.stdout == b""
    assert b"pybullet build time" not in done.stderr


# ---------------------------------------------------------------------------- trajectories
def test_trajectory_executes_and_reaches_its_goal(world: SimWorld) -> None:
    q0 = np.array(world.arm_positions())
    q1 = nudged(world, 0.25)
    trajectory = quintic(world.arm_joints, q0, q1, 1.5)
    execution = world.follow_trajectory(trajectory)
    with pytest.raises(ArmBusyError):
        world.follow_trajectory(trajectory)
    worst = 0.0

    def track() -> bool:
        nonlocal worst
        worst = max(worst, *map(abs, execution.feedback().error))
        return execution.done

    assert world.step_until(track, 3.5)
    assert execution.status == GoalStatus.SUCCEEDED
    assert result_of(execution).error_code == TrajectoryError.SUCCESSFUL
    assert world.arm_positions() == pytest.approx(q1.tolist(), abs=2e-3)
    feedback = execution.feedback()
    assert feedback.progress == 1.0 and feedback.time >= 1.5
    assert worst < 0.005


def test_subset_of_joints_and_late_first_point(world: SimWorld) -> None:
    q0 = world.arm_positions()
    names = world.arm_joints[1:3]
    goal = [q0[1] + 0.2, q0[2] - 0.2]
    trajectory = JointTrajectory(
        joint_names=names,
        points=[
            TrajectoryPoint(positions=[q0[1], q0[2]], time_from_start=0.5),
            TrajectoryPoint(positions=goal, time_from_start=1.5),
        ],
    )
    assert run(world, trajectory).status == GoalStatus.SUCCEEDED
    q = world.arm_positions()
    assert q[1:3] == pytest.approx(goal, abs=2e-3)
    assert q[0] == pytest.approx(q0[0], abs=2e-3) and q[3:] == pytest.approx(q0[3:], abs=2e-3)


def test_cancel_decelerates_within_limits(world: SimWorld) -> None:
    velocity_limits = np.array(world.spec.arm.velocity_limits)
    accel_limits = np.array(world.spec.arm.acceleration_limits)
    q0 = np.array(world.arm_positions())
    q1 = q0.copy()
    q1[0] += min(2.4, 0.9 * (world.robot.limits.upper[0] - q0[0]))  # a long sweep of joint 0
    # quintic: peak speed 1.875 D / T (90 % of the limit), peak acceleration 5.77 D / T^2
    duration = 1.875 * (q1[0] - q0[0]) / (0.9 * velocity_limits[0])
    assert 5.78 * (q1[0] - q0[0]) / duration**2 < accel_limits[0]
    execution = world.follow_trajectory(quintic(world.arm_joints, q0, q1, duration, n=40))
    assert world.step_until(lambda: execution.feedback().progress >= 0.45, duration)
    v_cancel = world.robot.measure_arm()[1]
    assert abs(v_cancel[0]) > 0.5 * velocity_limits[0]
    assert world.cancel_trajectory()
    speeds: list[np.ndarray] = []

    def record() -> bool:
        speeds.append(world.robot.measure_arm()[1])
        return execution.done

    assert world.step_until(record, 3.0)
    assert execution.status == GoalStatus.CANCELED
    assert result_of(execution).error_code == TrajectoryError.SUCCESSFUL
    speeds_array = np.array(speeds)
    stop_time = len(speeds) * world.dt
    bound = 1.5 * np.max(np.abs(v_cancel) / accel_limits)
    assert stop_time <= bound + 0.1
    assert np.all(np.abs(speeds_array) <= velocity_limits * 1.05)
    smoothed = np.convolve(speeds_array[:, 0], np.ones(6) / 6, mode="valid")
    decel = np.abs(np.diff(smoothed)) / world.dt
    assert decel.max() <= accel_limits[0] * 1.25
    world.step(48)
    assert np.all(np.abs(world.robot.measure_arm()[1]) < 0.01)
    stop = world.arm_positions()[0]
    assert q0[0] < stop < q1[0]  # stopped on the way, not snapped back or to the goal


def _bad(world: SimWorld, case: str) -> tuple[JointTrajectory, str, str]:
    """A bad trajectory and the two strings its error message must contain."""
    names = world.arm_joints
    q0 = world.arm_positions()
    good = quintic(names, q0, nudged(world, 0.1), 1.0, n=4)
    points = [
        TrajectoryPoint(
            positions=list(p.positions),
            time_from_start=p.time_from_start,
            velocities=list(p.velocities),
            accelerations=list(p.accelerations),
        )
        for p in good.points
    ]
    joint = names[2]
    if case == "unknown joint":
        return (
            JointTrajectory(joint_names=[*names[:-1], "elbow_of_doom"], points=points),
            "elbow_of_doom",
            names[0],
        )
    if case == "nan":
        points[2].positions[2] = math.nan
        return JointTrajectory(names, points), "point 2", joint
    if case == "times":
        points[3].time_from_start = points[2].time_from_start
        return JointTrajectory(names, points), "point 3", "increase"
    if case == "limits":
        upper = float(world.robot.limits.upper[2])
        points[4].positions[2] = upper + 0.2
        return JointTrajectory(names, points), "point 4", joint
    if case == "start":
        for p in points:
            p.positions[2] += 0.2
        return JointTrajectory(names, points), "point 0", joint
    if case == "ragged":
        points[1].velocities = points[1].velocities[:-1]
        return JointTrajectory(names, points), "point 1", "velocities"
    raise AssertionError(case)


@pytest.mark.parametrize("case", ["unknown joint", "nan", "times", "limits", "start", "ragged"])
def test_bad_trajectories_name_joint_and_point(world: SimWorld, case: str) -> None:
    trajectory, first, second = _bad(world, case)
    error = InvalidJointsError if case == "unknown joint" else InvalidTrajectoryError
    with pytest.raises(error) as info:
        world.follow_trajectory(trajectory)
    assert first in str(info.value) and second in str(info.value)
    expected = (
        TrajectoryError.INVALID_JOINTS if case == "unknown joint" else TrajectoryError.INVALID_GOAL
    )
    assert info.value.error_code == expected
    assert world.execution is None or world.execution.done


def test_drop_off_pressing_into_the_table_counts_as_reached(world: SimWorld) -> None:
    pick_block(world)
    lifted = block_position(world)
    assert lifted[2] == pytest.approx(BLOCK_REST[2] + 0.1, abs=5e-3)
    # Lower the tool so the block ends 0.4 mm below its resting height (into the table).
    tool = world.link_pose(TOOL)
    down = lifted[2] - (BLOCK_REST[2] - 0.0004)
    target = np.array(tool.position.as_list()) - [0.0, 0.0, down]
    place = ik(world, target, tool.orientation.as_list())
    execution = move_to(world, place, 1.5)
    assert execution.status == GoalStatus.SUCCEEDED, execution.result
    # Pushing 3 cm into the table is not reaching the goal.
    deep = ik(world, target - [0.0, 0.0, 0.03], tool.orientation.as_list())
    execution = move_to(world, deep, 1.0)
    assert execution.status == GoalStatus.ABORTED
    assert result_of(execution).error_code in {
        TrajectoryError.PATH_TOLERANCE_VIOLATED,
        TrajectoryError.GOAL_TOLERANCE_VIOLATED,
    }


# ---------------------------------------------------------------------------- gripper hardware
def test_wrong_hardware_is_refused(world: SimWorld) -> None:
    with pytest.raises(NoSuchHardwareError):
        if world.vacuum is not None:
            world.set_fingers(0.01)
        else:
            world.set_vacuum(True)


def test_vacuum_attaches_only_at_the_block(world: SimWorld) -> None:
    if world.vacuum is None:
        pytest.skip("this robot has no vacuum (its gripper hardware is fingers)")
    assert world.set_vacuum(True).holding == ""  # at the waiting pose: nothing at the cup
    world.step(24)
    assert world.vacuum_state().holding == ""
    world.set_vacuum(False)
    pick_block(world)
    assert world.vacuum_state().holding == "toy_block"
    assert block_position(world)[2] == pytest.approx(BLOCK_REST[2] + 0.1, abs=5e-3)
    world.set_vacuum(False)
    assert world.step_until(lambda: block_position(world)[2] < BLOCK_REST[2] + 0.001, 1.0)
    world.step(120)
    assert block_position(world)[2] == pytest.approx(BLOCK_REST[2], abs=1e-3)


def test_vacuum_refuses_over_capacity(world: SimWorld) -> None:
    if world.vacuum is None:
        pytest.skip("this robot has no vacuum (its gripper hardware is fingers)")
    world.spawn_model("anvil", "box", [0.1, 0.1, 0.05], 20.0, pose(0.7, 0.0, 0.8, 0.3))
    world.step(60)
    above = ik(world, *tool_target(world, "anvil", 0.025, 0.1))
    assert move_to(world, above).status == GoalStatus.SUCCEEDED
    touch = ik(world, *tool_target(world, "anvil", 0.025, 0.002))
    assert move_to(world, touch, 1.0).status == GoalStatus.SUCCEEDED
    state = world.set_vacuum(True)
    assert state.enabled and state.holding == ""
    assert "capacity" in world.vacuum.note
    world.set_vacuum(False)
    world.delete_model("anvil")


def test_fingers_close_on_the_block_and_lift_it(world: SimWorld) -> None:
    if world.fingers is None:
        pytest.skip("this robot has no fingers (its gripper hardware is a vacuum)")
    hardware = world.fingers.hardware
    assert world.fingers_state().position == pytest.approx(hardware.max_gap, abs=1e-4)
    pick_block(world)
    fingers = world.fingers_state()
    assert fingers.stalled and fingers.position == pytest.approx(0.035, abs=3e-3)
    world.step(240)  # held by friction alone for one more second
    assert block_position(world) == pytest.approx(np.add(BLOCK_REST, [0.0, 0.0, 0.1]), abs=5e-3)
    world.set_fingers(hardware.max_gap)
    assert world.step_until(lambda: block_position(world)[2] < BLOCK_REST[2] + 0.001, 1.0)


def _block_in_tool(world: SimWorld) -> tuple[np.ndarray, Rotation]:
    tool, block = world.link_pose(TOOL), world.get_model_state("toy_block")
    r_tool = Rotation.from_quat(tool.orientation.as_list())
    offset = np.subtract(block.position.as_list(), tool.position.as_list())
    return r_tool.inv().apply(offset), r_tool.inv() * Rotation.from_quat(
        block.orientation.as_list()
    )


def test_held_block_stays_put_through_fast_moves_and_is_let_go(world: SimWorld) -> None:
    """The block neither pivots nor slides in the fingers while the arm swings at full speed, and
    the fingers open freely once it is back on the table, frictionless while they open, without
    moving it (cylinder pads touching in one point pivoted it by degrees; stale contact points
    kept the pads stuck to it on opening; a pad opening off it dragged it by millimetres)."""
    if world.fingers is None:
        pytest.skip("this robot has no fingers (its gripper hardware is a vacuum)")
    grasp = ik(world, *tool_target(world, "toy_block", 0.0, 0.0))
    pick_block(world)
    lifted = np.array(world.arm_positions())
    offset0, rotation0 = _block_in_tool(world)
    swing = lifted.copy()
    swing[0] += 0.5  # shoulder yaw
    swing[4:7] += [0.8, -0.6, 1.2]  # the wrist
    move_to(world, swing, 1.0)
    move_to(world, lifted, 1.0)
    offset1, rotation1 = _block_in_tool(world)
    assert np.linalg.norm(offset1 - offset0) < 1e-3
    assert math.degrees((rotation0.inv() * rotation1).magnitude()) < 1.0
    assert world.fingers_state().stalled
    move_to(world, grasp, 1.5)
    put_down = block_position(world)
    hardware = world.fingers.hardware
    world.set_fingers(hardware.max_gap)
    assert _pad_friction(world) == [0.0] * len(world.fingers.pad_links)  # nothing to drag
    assert world.step_until(lambda: not world.fingers_state().moving, 1.0)
    fingers = world.fingers_state()
    assert not fingers.stalled
    assert fingers.position == pytest.approx(hardware.max_gap, abs=1e-3)
    assert np.linalg.norm(np.subtract(block_position(world), put_down)) < 5e-4
    assert _pad_friction(world) == [hardware.friction] * len(world.fingers.pad_links)


def test_held_block_does_not_creep_over_repeated_swings(world: SimWorld) -> None:
    """Four swings of the shoulder, elbow and wrist within Baxter's acceleration limit leave the
    block where it was in the fingers, which hold it with the hardware's holding force (squeezed
    at the full 20 N, Bullet's solver residue turned it by 3.9° over these swings); put down,
    the fingers open off it without pushing it (cached pad contacts kept the normals of earlier
    hand poses and pushed it along them)."""
    fingers = world.fingers
    if fingers is None:
        pytest.skip("this robot has no fingers (its gripper hardware is a vacuum)")
    pick_block(world)
    holding = fingers.force()
    high = ik(world, *tool_target(world, "toy_block", 0.0, 0.15))  # clear of the table
    move_to(world, high, 1.0)
    offset0, rotation0 = _block_in_tool(world)
    rng = np.random.default_rng(0)
    limits = world.robot.limits
    for _ in range(4):
        swing = high.copy()
        swing[[0, 1, 3]] += rng.uniform([-0.5, -0.2, -0.3], [0.5, 0.2, 0.3])
        swing[4:7] += rng.uniform(-1.0, 1.0, 3)
        swing = np.clip(swing, limits.lower + 0.05, limits.upper - 0.05)
        duration = max(0.5, math.sqrt(5.78 * np.max(np.abs(swing - high)) / 2.0))  # 2 rad/s²
        move_to(world, swing, duration)
        move_to(world, high, duration)
    offset1, rotation1 = _block_in_tool(world)
    assert np.linalg.norm(offset1 - offset0) < 5e-4
    assert math.degrees((rotation0.inv() * rotation1).magnitude()) < 0.5
    assert holding == fingers.hardware.holding_force
    world.set_fingers(fingers.hardware.max_gap)
    assert fingers.force() == fingers.hardware.max_effort  # opens with the full force


def _tool_over(x: float, y: float, yaw: float, above: float) -> tuple:
    """Tool pose from above holding the block at rest at (x, y) [m] and ``yaw`` [rad], ``above``
    [m] higher (as :func:`tool_target` for a pose the block is not at yet)."""
    r_tool = Rotation.from_euler("z", yaw) * Rotation.from_quat([0.0, 1.0, 0.0, 0.0]).inv()
    return np.array([x, y, BLOCK_REST[2] - 0.0004 + above]), r_tool.as_quat()


def test_fingers_open_off_a_placed_block_without_pushing_it(world: SimWorld) -> None:
    """Three pick-and-places in sequence (each picks the block where the last one left it): the
    opening fingers move no block by more than 0.2 mm. Bullet updates a cached contact point's
    normal only when a new point lands on it; as the hand turned, some of the pads' points kept
    older normals (up to 120° off), and in the third of these a pad opening off the block pushed
    it 0.53 mm along one (6 mm in one fleet trial of 47)."""
    fingers = world.fingers
    if fingers is None:
        pytest.skip("this robot has no fingers (its gripper hardware is a vacuum)")
    rng = np.random.default_rng(0)
    for _ in range(3):
        approach = ik(world, *tool_target(world, "toy_block", 0.0, 0.1))
        move_to(world, approach, 2.0)
        move_to(world, ik(world, *tool_target(world, "toy_block", 0.0, 0.0)), 1.0)
        world.set_fingers(0.0, 20.0)
        assert world.step_until(lambda: world.fingers_state().stalled, 1.0)
        move_to(world, approach, 1.0)
        x, y, yaw = (
            rng.uniform(0.5, 0.72),
            rng.uniform(-0.35, -0.05),
            rng.uniform(-math.pi, math.pi),
        )
        above = ik(world, *_tool_over(x, y, yaw, 0.1))
        move_to(world, above, 2.0)
        move_to(world, ik(world, *_tool_over(x, y, yaw, 0.0)), 1.0)
        world.step(24)
        put_down = block_position(world)
        world.set_fingers(fingers.hardware.max_gap)
        assert world.step_until(lambda: not world.fingers_state().moving, 1.0)
        assert np.linalg.norm(np.subtract(block_position(world), put_down)[:2]) < 2e-4
        move_to(world, above, 1.0)


def _pad_friction(world: SimWorld) -> list[float]:
    fingers = world.fingers
    assert fingers is not None
    return [
        float(fingers.client.getDynamicsInfo(fingers.robot.body, link)[1])
        for link in fingers.pad_links
    ]


def test_fingers_close_fully_on_nothing(world: SimWorld) -> None:
    if world.fingers is None:
        pytest.skip("this robot has no fingers (its gripper hardware is a vacuum)")
    world.set_fingers(0.0)
    assert world.step_until(lambda: not world.fingers_state().moving, 1.0)
    fingers = world.fingers_state()
    assert not fingers.stalled
    assert fingers.position == pytest.approx(world.fingers.hardware.min_gap, abs=1e-3)


def test_depth_keeps_the_still_bodies_and_renders_what_moves(world: SimWorld) -> None:
    """The camera keeps the robot's and the table's depth while they keep still and renders
    only the window where the moving models are: the depth equals a full render's (to float
    rounding, far below the 1 mm quantum) after a block moves and after the arm moves."""
    camera = world.camera
    assert camera is not None
    floor = world._ground

    def check() -> None:
        fast = camera.depth_metres(world.capture_depth())
        full = camera.depth_metres(camera.capture(world.client, world.sim_time, floor=floor))
        assert np.abs(fast - full).max() < 5e-5

    check()
    before = camera.depth_metres(world.capture_depth())
    world.set_model_state("toy_block", Pose(Point(0.75, -0.1, 0.7925), Quaternion()))
    world.step(2)
    check()
    assert (np.abs(camera.depth_metres(world.capture_depth()) - before) > 0.01).sum() > 500
    world.robot.reset_arm(np.array(world.spec.arm.waiting_pose) + 0.2)
    check()


def test_the_arm_at_its_waiting_pose_hides_none_of_the_table(world: SimWorld) -> None:
    """The premise of object_finder's robot filtering by region (docs/perception.md): every
    pixel where the camera sees the table with the robot hidden still shows the table with the
    robot there (segmentation masks of TinyRenderer)."""
    from services.executor.bullet import pybullet
    from services.executor.depth_camera import _hidden

    camera, client, p = world.camera, world.client, pybullet()
    assert camera is not None
    table = world._models["table"].body

    def segmentation() -> np.ndarray:
        w, h = camera.spec.width, camera.spec.height
        seg = client.getCameraImage(
            w, h, camera._view, camera._projection, renderer=p.ER_TINY_RENDERER, shadow=0
        )[4]
        return np.asarray(seg).reshape(h, w) & ((1 << 24) - 1)

    with _hidden(client, [world.robot.body]):
        alone = segmentation() == table
    shown = segmentation()
    assert alone.sum() > 50_000 and (shown[alone] == table).all()
    assert (shown == world.robot.body).sum() > 5_000  # the robot is in view, behind the table


# ---------------------------------------------------------------------------- same physics
#: Where a fresh world's scripted pick-and-place (:func:`_scripted_pick_and_place`) leaves the
#: block [m] and its yaw [rad]: a change to how the loop measures, commands or steps must leave
#: it there within 1e-6 m. Bullet is deterministic for one build; a new PyBullet release may
#: move it, and then these are recorded again from the release's first run (and said so).
#: Recorded first before the executor's stepping was made cheaper (docs/performance.md); again
#: when the executor began to load the simulator's model (joints nothing drives fixed, rigidly
#: joined links merged, robots/rigid_merge.py): the block then ended 4 µm / 5 µrad (UR10) and
#: 82 µm / 0.16 mrad (Baxter) from where it had, the solver's tolerance carried through
#: a grasp (the models' free motion agrees within 1e-5 rad, tests/test_rigid_merge.py).
PLACED = {
    "ur10": ((0.620004072320114, -0.15000719412101116, 0.7924854512440462), 0.7000084428948569),
    "baxter": ((0.6199430422920837, -0.14992343699761992, 0.7924854504016964), 0.7002842904649378),
}


def _scripted_pick_and_place(world: SimWorld) -> Pose:
    """Pick the block, carry it to (0.62, -0.15) turned to yaw 0.7 rad, put it down, let go,
    lift the tool off and let the world settle; the block's pose then."""
    pick_block(world)
    x, y, yaw = 0.62, -0.15, 0.7
    if world.vacuum is not None:  # the tool at the block's top face, 2 mm above it at the grasp
        r_tool = Rotation.from_euler("z", yaw) * Rotation.from_quat([0.0, 1.0, 0.0, 0.0]).inv()
        over = (np.array([x, y, BLOCK_REST[2] + 0.0175 + 0.1]), r_tool.as_quat())
        down = (over[0] - [0.0, 0.0, 0.098], over[1])
    else:
        over, down = _tool_over(x, y, yaw, 0.1), _tool_over(x, y, yaw, 0.0)
    above = ik(world, *over)
    assert move_to(world, above, 2.0).status == GoalStatus.SUCCEEDED
    assert move_to(world, ik(world, *down), 1.0).status == GoalStatus.SUCCEEDED
    if world.fingers is None:
        world.set_vacuum(False)
    else:
        world.set_fingers(world.fingers.hardware.max_gap)
        assert world.step_until(lambda: not world.fingers_state().moving, 1.0)
    assert move_to(world, above, 1.0).status == GoalStatus.SUCCEEDED
    world.step(240)
    return world.get_model_state("toy_block")


@pytest.mark.parametrize("robot", ["ur10", "baxter"])
def test_a_pick_and_place_ends_where_it_always_did(robot: str) -> None:
    """The same scripted pick-and-place in a fresh world puts the block where it did before the
    loop was optimised (the physics unchanged), within 1e-6 m and 1e-6 rad."""
    with SimWorld(robot) as world:
        placed = _scripted_pick_and_place(world)
    position, yaw = PLACED[robot]
    assert placed.position.as_list() == pytest.approx(list(position), abs=1e-6)
    assert yaw_of(placed) == pytest.approx(yaw, abs=1e-6)

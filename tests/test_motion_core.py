"""cart_move's motion core: IK, straight lines, ruckig timing, collision checks, plans.

Both robots, no processes: the planner is driven directly. The example task
(:mod:`objectgrabber.example_task`): the toy block at (0.5, −0.35, 0.7921) m in system_ref_frame
(= world), picked at yaw 2.0011 rad and dropped at yaw π; gripper = X_world_obj · inv(X_grip_obj),
approach/depart 0.1 m back along the gripper z.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import pytest

from objectgrabber import example_task
from objectgrabber.transforms import (
    Matrix,
    inverse,
    make,
    position_error,
    rotation_error,
    translation,
)
from services.cart_move.cartesian_path import plan_line
from services.cart_move.collision import AllowedContacts, CollisionChecker, pair
from services.cart_move.errors import (
    CollisionError,
    JointLimitError,
    MotionError,
    PathNotValidError,
    TimingError,
    UnreachableError,
)
from services.cart_move.kinematics import ArmKinematics, arm_kinematics
from services.cart_move.planner import CollisionQuery, MotionPlanner, Plan, PlanKind
from services.cart_move.timing import minimum_time
from services.cart_move.world import AttachedObject, Obstacle, model_of, obstacles_from_world

ROBOTS = ["ur10", "baxter"]
BLOCK_SIZE = (0.2, 0.035, 0.035)
BLOCK_XYZ = (*example_task.BLOCK_XY, example_task.BLOCK_Z)
PICK_YAW = example_task.PICK_YAW
DROP_YAW = example_task.PLACE_YAW
#: Object frame relative to the gripper frame (vacuum on the top face, jaws at the centre).
GRIP_OFFSET = {"ur10": 0.0175, "baxter": 0.0}
#: The simulator's world file without its toy block: the table and the floor.
TABLE = obstacles_from_world(exclude=("toy_block",))


def object_pose(yaw: float) -> Matrix:
    return make(BLOCK_XYZ, (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)))


@dataclass
class Task:
    """The example task's key poses and world for one robot."""

    robot: str
    kin: ArmKinematics
    checker: CollisionChecker
    planner: MotionPlanner
    T_grip_obj: Matrix
    grasp: Matrix
    approach: Matrix
    place: Matrix
    drop_approach: Matrix

    def block(self, yaw: float) -> Obstacle:
        return Obstacle("toy_block", "box", BLOCK_SIZE, object_pose(yaw))

    def held(self) -> AttachedObject:
        return AttachedObject("toy_block", "box", BLOCK_SIZE, self.T_grip_obj)


@pytest.fixture(scope="module", params=ROBOTS)
def task(request: pytest.FixtureRequest) -> Task:
    robot = request.param
    kin = arm_kinematics(robot)
    checker = CollisionChecker(kin.spec)
    planner = MotionPlanner(kin, checker)
    T_grip_obj = make((0.0, 0.0, GRIP_OFFSET[robot]), (0.0, 1.0, 0.0, 0.0))
    grasp = object_pose(PICK_YAW) @ inverse(T_grip_obj)
    place = object_pose(DROP_YAW) @ inverse(T_grip_obj)
    back = translation(0.0, 0.0, -0.1)
    return Task(robot, kin, checker, planner, T_grip_obj, grasp, grasp @ back, place, place @ back)


def assert_pose_close(a: Matrix, b: Matrix, position: float = 1e-4, rotation: float = 0.01) -> None:
    assert position_error(a, b) <= position, f"{position_error(a, b) * 1e3:.4f} mm"
    assert rotation_error(a, b) <= rotation, f"{rotation_error(a, b):.5f} rad"


def assert_within_limits(plan: Plan, task: Task, speed_factor: float = 1.0) -> None:
    """Finite differences at the sample step respect every velocity/acceleration/jerk limit."""
    limits = task.planner.limits.scaled(speed_factor)
    q = plan.positions
    h = float(plan.times[1] - plan.times[0])
    assert np.allclose(np.diff(plan.times), h, rtol=1e-9, atol=1e-12), "uniform sampling"
    assert h <= task.planner.dt + 1e-12
    tol = 1.02
    checks = (
        ("velocity", np.diff(q, 1, axis=0) / h, limits.velocity),
        ("acceleration", np.diff(q, 2, axis=0) / h**2, limits.acceleration),
        ("jerk", np.diff(q, 3, axis=0) / h**3, limits.jerk),
    )
    for name, values, limit in checks:
        worst = np.max(np.abs(values), axis=0) / limit
        assert np.all(worst <= tol), f"{name} exceeds its limit: ratios {np.round(worst, 3)}"
    # The profile's own velocities/accelerations agree with the limits too.
    assert np.all(np.max(np.abs(plan.velocities), axis=0) <= limits.velocity * tol)
    assert np.all(np.max(np.abs(plan.accelerations), axis=0) <= limits.acceleration * tol)
    # Rest to rest, ending exactly at the goal.
    assert np.allclose(plan.velocities[[0, -1]], 0.0, atol=1e-9)
    assert np.allclose(plan.positions[0], plan.q_start, atol=1e-9)
    assert np.allclose(plan.positions[-1], plan.q_end, atol=1e-9)


def plan_example(task: Task, speed_factor: float = 1.0) -> list[Plan]:
    """waiting → approach (joint) → grasp (line) → depart (line) → drop approach (joint) →
    place (line) → depart (line), each checked against the table and the block."""
    pl, table = task.planner, TABLE
    gripper_block = AllowedContacts(always=frozenset({pair("gripper", "toy_block")}))
    task.checker.set_world([*table, task.block(PICK_YAW)])
    approach = pl.plan_joint_to_pose(task.kin.waiting_pose, task.approach, speed_factor)
    grasp = pl.plan_line(
        approach.q_end, task.grasp, speed_factor, CollisionQuery(None, gripper_block)
    )
    task.checker.set_world(table)
    lift_off = AllowedContacts(near_start=frozenset({pair("attached", "table")}))
    depart = pl.plan_line(
        grasp.q_end, task.approach, speed_factor, CollisionQuery(task.held(), lift_off)
    )
    carry = pl.plan_joint_to_pose(
        depart.q_end, task.drop_approach, speed_factor, CollisionQuery(task.held())
    )
    set_down = AllowedContacts(near_end=frozenset({pair("attached", "table")}))
    place = pl.plan_line(
        carry.q_end, task.place, speed_factor, CollisionQuery(task.held(), set_down)
    )
    task.checker.set_world([*table, task.block(DROP_YAW)])
    leave = pl.plan_line(
        place.q_end, task.drop_approach, speed_factor, CollisionQuery(None, gripper_block)
    )
    return [approach, grasp, depart, carry, place, leave]


# ------------------------------------------------------------------------------ kinematics


def test_tool_frame_is_generic_gripper_frame(task: Task) -> None:
    assert task.kin.tool_frame == "generic_gripper_frame"
    assert "generic_gripper_frame" in list(task.kin.robot.frame_names())
    # PyBullet's FK of the same URDF agrees with placo's.
    q = task.kin.waiting_pose
    assert_pose_close(task.checker.tool_pose(q), task.kin.fk(q), 1e-6, 1e-6)


def test_ik_round_trip(task: Task) -> None:
    kin = task.kin
    rng = np.random.default_rng(7)
    for _ in range(12):
        # A reachable pose near the waiting pose's workspace, IK seeded from the waiting pose.
        q_true = np.clip(kin.waiting_pose + rng.uniform(-0.6, 0.6, kin.dof), kin.lower, kin.upper)
        target = kin.fk(q_true)
        q = kin.ik(target, kin.waiting_pose, rng=rng)
        assert kin.within_limits(q)
        assert_pose_close(kin.fk(q), target)


@pytest.mark.parametrize("name", ["approach", "grasp", "drop_approach", "place"])
def test_cold_seed_ik_finds_example_poses(task: Task, name: str) -> None:
    kin = task.kin
    target = getattr(task, name)
    rng = np.random.default_rng(3)
    cold = kin.random_joints(rng)
    solutions = kin.ik_solutions(target, cold, restarts=8, rng=rng)
    assert solutions, "no solution"
    for solution in solutions:
        assert kin.within_limits(solution.q)
        assert_pose_close(kin.fk(solution.q), target)
    distances = [s.distance for s in solutions]
    assert distances == sorted(distances)
    # Distinct solutions only.
    for i, a in enumerate(solutions):
        for b in solutions[i + 1 :]:
            assert np.max(np.abs(a.q - b.q)) > 1e-4


def test_solutions_shift_by_two_pi_toward_the_seed() -> None:
    kin = arm_kinematics("ur10")
    q = kin.waiting_pose.copy()
    q[5] = 2 * math.pi - 0.3  # wrist_3 on its upper branch
    target = kin.fk(q)
    solution = kin.ik(target, q, restarts=4)
    assert abs(solution[5] - q[5]) < 0.1
    shifted = kin.shift_toward(np.array([0.0, 0.0, 0.0, 0.0, 0.0, -0.2]), q)
    assert shifted[5] == pytest.approx(2 * math.pi - 0.2)


def test_joints_outside_limits_are_refused(task: Task) -> None:
    q = task.kin.upper + 0.1
    with pytest.raises(JointLimitError, match="outside the joint limits"):
        task.planner.plan_joint(task.kin.waiting_pose, q)
    with pytest.raises(JointLimitError, match="expected"):
        task.planner.plan_joint(task.kin.waiting_pose, [0.0, 0.0])


# ------------------------------------------------------------------------------ the task


def test_example_task_reachable_and_collision_free(task: Task) -> None:
    plans = plan_example(task)
    assert [p.kind for p in plans] == [
        PlanKind.JOINT_TO_POSE,
        PlanKind.LINE,
        PlanKind.LINE,
        PlanKind.JOINT_TO_POSE,
        PlanKind.LINE,
        PlanKind.LINE,
    ]
    targets = [
        task.approach,
        task.grasp,
        task.approach,
        task.drop_approach,
        task.place,
        task.drop_approach,
    ]
    for plan, target in zip(plans, targets, strict=True):
        assert_pose_close(task.kin.fk(plan.q_end), target)
        assert plan.bound <= plan.duration + 1e-9
    for before, after in itertools.pairwise(plans):
        assert np.allclose(before.q_end, after.q_start)
    ratio = sum(p.duration for p in plans) / sum(p.bound for p in plans)
    assert ratio <= 1.15


def test_descent_stays_on_the_line(task: Task) -> None:
    task.checker.set_world(TABLE)
    q_approach = task.kin.ik(task.approach, task.kin.waiting_pose)
    plan = task.planner.plan_line(q_approach, task.grasp)
    a, b = task.approach[:3, 3], task.grasp[:3, 3]
    axis = (b - a) / np.linalg.norm(b - a)
    for q in plan.positions:
        pose = task.kin.fk(q)
        offset = pose[:3, 3] - a
        along = float(np.dot(offset, axis))
        assert -1e-4 <= along <= 0.1 + 1e-4
        assert np.linalg.norm(offset - along * axis) <= 0.002
        assert rotation_error(pose, task.grasp) <= 0.01


def test_a_line_led_by_one_joint_runs_at_the_time_optimal_bound(task: Task) -> None:
    """Baxter's descent is set by one joint moving one way: timed by that joint's travel, the
    line takes its bound. The UR10's two leading joints trade off along the line; the tool
    travel parameter stays the faster there (3.5 % over the bound)."""
    task.checker.set_world(TABLE)
    q_approach = task.kin.ik(task.approach, task.kin.waiting_pose)
    plan = task.planner.plan_line(q_approach, task.grasp)
    assert_within_limits(plan, task)
    ratio = plan.duration / plan.bound
    assert ratio <= (1.005 if task.robot == "baxter" else 1.04), ratio
    path = plan_line(task.kin, q_approach, task.grasp)
    still = int(np.argmin(np.abs(path.q[-1] - path.q[0])))
    assert path.by_joint_travel(still) is None  # a joint that barely moves cannot lead


@pytest.mark.parametrize("speed_factor", [1.0, 0.5])
def test_trajectories_respect_limits(task: Task, speed_factor: float) -> None:
    task.checker.set_world(TABLE)
    pl = task.planner
    joint = pl.plan_joint_to_pose(task.kin.waiting_pose, task.approach, speed_factor)
    line = pl.plan_line(joint.q_end, task.grasp, speed_factor)
    dp = pl.plan_line_dp(line.q_end, [0.05, 0.05, 0.1], speed_factor)
    back = pl.plan_waiting(dp.q_end, speed_factor)
    for plan in (joint, line, dp, back):
        assert_within_limits(plan, task, speed_factor)
    assert back.kind is PlanKind.WAITING
    assert np.allclose(back.q_end, task.kin.waiting_pose)
    p0, p1 = task.kin.fk(line.q_end), task.kin.fk(dp.q_end)
    assert np.allclose(p1[:3, 3] - p0[:3, 3], [0.05, 0.05, 0.1], atol=1e-4)
    assert rotation_error(p0, p1) <= 1e-4


def test_speed_factor_half_doubles_every_duration(task: Task) -> None:
    task.checker.set_world(TABLE)
    pl = task.planner
    q_approach = task.kin.ik(task.approach, task.kin.waiting_pose)
    for plan in (
        lambda f: pl.plan_joint(task.kin.waiting_pose, q_approach, f),
        lambda f: pl.plan_line(q_approach, task.grasp, f),
    ):
        full, half = plan(1.0), plan(0.5)
        assert half.duration == pytest.approx(2.0 * full.duration, rel=1e-6)
        assert half.bound == pytest.approx(2.0 * full.bound, rel=1e-6)
    with pytest.raises(TimingError, match="speed_factor"):
        pl.plan_joint(task.kin.waiting_pose, q_approach, 1.5)


def test_time_rescale(task: Task) -> None:
    task.checker.set_world(TABLE)
    pl = task.planner
    q_approach = task.kin.ik(task.approach, task.kin.waiting_pose)
    plan = pl.plan_joint(task.kin.waiting_pose, q_approach)
    slow = pl.rescale(plan, 2.0)
    assert slow.duration == pytest.approx(2.0 * plan.duration)
    assert np.allclose(slow.positions[-1], plan.positions[-1])
    assert_within_limits(slow, task)
    with pytest.raises(TimingError, match="takes a stretch ≥"):
        pl.rescale(plan, 0.5)


def test_time_optimal_bound_is_the_slowest_joint() -> None:
    kin = arm_kinematics("ur10")
    pl = MotionPlanner(kin)
    q0 = kin.waiting_pose
    q1 = q0 + np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    plan = pl.plan_joint(q0, q1)
    # One joint moving alone: the synchronised profile is the bound itself.
    assert plan.duration == pytest.approx(plan.bound, rel=1e-9)
    assert minimum_time(q0, q0, pl.limits) == 0.0


# ------------------------------------------------------------------------------ failures


def test_pose_out_of_reach_raises_with_the_waypoint(task: Task) -> None:
    task.checker.set_world(TABLE)
    q_approach = task.kin.ik(task.approach, task.kin.waiting_pose)
    far = task.approach @ translation(0.0, 0.0, 0.0)
    far[:3, 3] += [2.5, 0.0, 0.0]
    with pytest.raises(PathNotValidError, match=r"waypoint \d+ of \d+ .* is unreachable") as info:
        task.planner.plan_line(q_approach, far)
    assert info.value.waypoint is not None and info.value.waypoint > 0
    assert f"waypoint {info.value.waypoint} of" in str(info.value)
    with pytest.raises(UnreachableError, match="no IK solution"):
        task.planner.plan_joint_to_pose(q_approach, far)


def test_joint_jump_between_waypoints_is_refused() -> None:
    kin = arm_kinematics("ur10")
    q = kin.ik(translation(0.0, 0.0, 0.0) @ kin.fk(kin.waiting_pose), kin.waiting_pose)
    goal = kin.fk(q)
    goal[:3, 3] += [0.0, 0.0, -0.1]
    # With an absurdly small allowed joint step every step looks like a jump between branches.
    with pytest.raises(PathNotValidError, match="jumps") as info:
        plan_line(kin, q, goal, max_joint_step=1e-4)
    assert info.value.waypoint == 1
    assert plan_line(kin, q, goal).q.shape[1] == kin.dof


def test_zero_length_moves_are_stationary_plans(task: Task) -> None:
    q = task.kin.waiting_pose
    for plan in (
        task.planner.plan_line(q, task.kin.fk(q)),
        task.planner.plan_joint(q, q),
        task.planner.plan_line_dp(q, [0.0, 0.0, 0.0]),
    ):
        assert plan.duration == 0.0
        assert plan.positions.shape == (1, task.kin.dof)
        assert np.allclose(plan.q_end, q)


def test_path_through_the_table_is_refused(task: Task) -> None:
    task.checker.set_world(TABLE)
    q_approach = task.kin.ik(task.approach, task.kin.waiting_pose)
    with pytest.raises(CollisionError, match="table") as info:
        task.planner.plan_line_dp(q_approach, [0.0, 0.0, -0.2])
    assert "table" in {model_of(name) for name in info.value.pair}
    # A joint move that ends under the table top is refused, or goes around the top (Baxter
    # can reach under it from the side) and then touches nothing.
    below = task.approach @ translation(0.0, 0.0, 0.2)
    try:
        plan = task.planner.plan_joint_to_pose(task.kin.waiting_pose, below)
    except CollisionError:
        return
    assert plan.planner != "direct"
    task.checker.check_path(plan.positions)


def test_grasp_contact_is_only_allowed_when_intended() -> None:
    kin = arm_kinematics("ur10")
    checker = CollisionChecker(kin.spec)
    planner = MotionPlanner(kin, checker)
    T_grip_obj = make((0.0, 0.0, 0.0175), (0.0, 1.0, 0.0, 0.0))
    grasp = object_pose(PICK_YAW) @ inverse(T_grip_obj)
    approach = grasp @ translation(0.0, 0.0, -0.1)
    checker.set_world(
        [
            *TABLE,
            Obstacle("toy_block", "box", BLOCK_SIZE, object_pose(PICK_YAW)),
        ]
    )
    q_approach = kin.ik(approach, kin.waiting_pose)
    with pytest.raises(CollisionError) as info:
        planner.plan_line(q_approach, grasp)
    assert set(info.value.pair) == {"vacuum_cup", "toy_block"}
    allowed = AllowedContacts(always=frozenset({pair("gripper", "toy_block")}))
    planner.plan_line(q_approach, grasp, collision=CollisionQuery(None, allowed))
    # The held block may touch the table near the place pose only.
    held = AttachedObject("toy_block", "box", BLOCK_SIZE, T_grip_obj)
    checker.set_world(TABLE)
    with pytest.raises(CollisionError, match="table"):
        planner.plan_line(q_approach, grasp, collision=CollisionQuery(held))
    near_end = AllowedContacts(near_end=frozenset({pair("attached", "table")}))
    planner.plan_line(q_approach, grasp, collision=CollisionQuery(held, near_end))
    checker.close()


def test_self_collision_is_checked() -> None:
    kin = arm_kinematics("ur10")
    checker = CollisionChecker(kin.spec)
    # Elbow folded fully back: the wrist meets the upper arm / shoulder.
    q = np.array([0.0, -1.57, 3.1, -1.57, 1.57, 0.0])
    contacts = checker.contacts(q)
    assert contacts, "a folded elbow should collide"
    assert not checker.contacts(kin.waiting_pose)
    checker.close()


def test_a_world_set_again_follows_every_move() -> None:
    """set_world skips a world equal to the one last set (cart_move sets the scene at every
    request), never one where a model moved, changed size or appeared."""
    kin = arm_kinematics("ur10")
    checker = CollisionChecker(kin.spec)
    grasp = object_pose(PICK_YAW) @ inverse(make((0.0, 0.0, 0.0175), (0.0, 1.0, 0.0, 0.0)))
    q = kin.ik(grasp, kin.waiting_pose)
    here = Obstacle("toy_block", "box", BLOCK_SIZE, object_pose(PICK_YAW))
    far = translation(3.0, 0.0, 0.0) @ object_pose(PICK_YAW)

    def touches(name: str = "toy_block") -> bool:
        return any(name in (c.a, c.b) for c in checker.contacts(q))

    def block(size: tuple[float, ...] = BLOCK_SIZE, pose: Matrix = here.pose) -> Obstacle:
        return Obstacle("toy_block", "box", size, pose)

    checker.set_world([*TABLE, here])
    assert touches()
    checker.set_world([*TABLE, block()])
    assert touches()  # the same world again
    checker.set_world([*TABLE, block(pose=far)])
    assert not touches()  # the same model moved away
    checker.set_world([*TABLE, block()])
    assert touches()  # ... and back
    checker.set_world([*TABLE, block((0.01, 0.01, 0.01))])
    assert not touches()  # shrunk to a dot at its centre, 17 mm below the gripper
    checker.set_world([*TABLE, block(), Obstacle("lid", "box", (0.3, 0.3, 0.05), far)])
    assert touches() and not touches("lid")
    checker.set_world([*TABLE, Obstacle("lid", "box", (0.3, 0.3, 0.05), here.pose)])
    assert touches("lid") and not touches()  # one model gone, another where it was
    checker.close()


def test_a_finely_sampled_path_is_checked_at_the_resolution_not_at_every_sample() -> None:
    """A trajectory sampled every 10 ms holds more samples than its joint travel needs: the
    check keeps the ends and enough samples between that every sample lies within the
    resolution of a checked one, and no two checked samples are farther apart than that."""
    from services.cart_move.collision import _densify, _thin

    t = np.linspace(0.0, 1.0, 101)[:, None]
    # rest to rest: 1 rad on the first joint, 0.4 rad on the second
    path = np.hstack([1.0 * (3 * t**2 - 2 * t**3), -0.4 * t, np.zeros_like(t)])
    resolution = 0.02
    checked = _densify(_thin(path, resolution), resolution)
    assert 50 <= len(checked) <= 0.8 * len(path)
    assert checked[0] == pytest.approx(path[0]) and checked[-1] == pytest.approx(path[-1])
    assert np.max(np.abs(np.diff(checked, axis=0))) <= resolution + 1e-12
    nearest = np.min(np.max(np.abs(path[:, None, :] - checked[None, :, :]), axis=2), axis=1)
    assert np.max(nearest) <= resolution + 1e-12
    coarse = path[::25]  # samples farther apart than the resolution are filled in
    filled = _densify(_thin(coarse, resolution), resolution)
    assert np.max(np.abs(np.diff(filled, axis=0))) <= resolution + 1e-12


def test_a_goal_on_a_joint_limit_is_clamped_not_sent_past_it(task: Task) -> None:
    """A plan to a goal exactly at a joint limit is clamped where rounding takes a sample just
    past it (the executor refuses any point past the URDF limits: 3 of 500 Baxter soak trials
    ended so); a path farther out is refused as a plan."""
    kin, planner = task.kin, task.planner
    q0 = np.array(kin.spec.arm.waiting_pose, dtype=float)
    goal = q0.copy()
    goal[-1] = kin.upper[-1]
    plan = planner.plan_joint(q0, goal)
    assert np.all(plan.positions <= kin.upper) and np.all(plan.positions >= kin.lower)
    past = plan.positions.copy()
    past[len(past) // 2, -1] = kin.upper[-1] + 5e-4
    planner._keep_within_limits(past)
    assert past[len(past) // 2, -1] == kin.upper[-1]
    past[len(past) // 2, -1] = kin.upper[-1] + 0.01
    with pytest.raises(MotionError, match="limits"):
        planner._keep_within_limits(past)

"""Joint-space planning around obstacles (OMPL's RRTConnect) in cart_move's planner, no processes.

Both robots: a bar across the way from the waiting pose to the example approach pose blocks the
direct move of every IK solution; the planner goes around it, the timed trajectory is
collision-free at the checker's resolution and within the limits. A straight line through the
bar still fails naming it; a goal the search cannot reach ends within its budget.
"""

from __future__ import annotations

import itertools
import math
import time

import numpy as np
import pytest

from objectgrabber.transforms import Matrix, inverse, make, translation
from services.cart_move.collision import CollisionChecker
from services.cart_move.detour import PLANNER_NAME, find_detour
from services.cart_move.errors import CollisionError, NoPathError, PlanningTimeoutError
from services.cart_move.kinematics import arm_kinematics
from services.cart_move.planner import DETOUR_CLEARANCE, DETOUR_SWEEP, DIRECT, MotionPlanner
from services.cart_move.timing import joint_profile
from services.cart_move.world import Obstacle, obstacles_from_world

TABLE = obstacles_from_world(exclude=("toy_block",))
GRIP_OFFSET = {"ur10": 0.0175, "baxter": 0.0}
#: A crossbar on two posts across the table, where it blocks each arm's direct approach.
CROSSBAR = {"ur10": (-0.4, 1.1), "baxter": (-0.5, 1.1)}


def crossbar(y: float, z: float, x: float = 0.45) -> list[Obstacle]:
    """A 0.7 m bar along x at (x, y, z) on two posts standing on the table top [m]."""
    h = z - 0.775
    return [
        Obstacle("bar", "box", (0.7, 0.04, 0.04), translation(x, y, z)),
        Obstacle("post_a", "cylinder", (0.04, h), translation(x - 0.33, y, 0.775 + h / 2)),
        Obstacle("post_b", "cylinder", (0.04, h), translation(x + 0.33, y, 0.775 + h / 2)),
    ]


def approach_pose(robot: str, yaw: float = 2.0011) -> Matrix:
    obj = make((0.5, -0.35, 0.7921), (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)))
    grip = make((0.0, 0.0, GRIP_OFFSET[robot]), (0.0, 1.0, 0.0, 0.0))
    return obj @ inverse(grip) @ translation(0.0, 0.0, -0.1)


@pytest.mark.parametrize("robot", ["ur10", "baxter"])
def test_a_blocked_approach_is_planned_around_the_obstacle(robot: str) -> None:
    kin = arm_kinematics(robot)
    checker = CollisionChecker(kin.spec)
    planner = MotionPlanner(kin, checker)
    checker.set_world([*TABLE, *crossbar(*CROSSBAR[robot])])
    goal = approach_pose(robot)
    plan = planner.plan_joint_to_pose(kin.waiting_pose, goal)
    assert plan.planner == PLANNER_NAME
    assert plan.planning_time > 0.0  # how long: bench/obstacles.py
    # it ends at the pose, never touches anything and stays within the limits
    assert np.allclose(kin.fk(plan.q_end), goal, atol=1e-4)
    checker.check_path(plan.positions, resolution=0.01)
    h = float(plan.times[1] - plan.times[0])
    assert np.all(np.abs(plan.velocities) <= planner.limits.velocity * 1.001)
    assert np.all(np.abs(np.diff(plan.positions, axis=0)) / h <= planner.limits.velocity * 1.02)
    assert np.allclose(plan.velocities[[0, -1]], 0.0, atol=1e-9)
    assert plan.duration >= plan.bound
    # the direct move to the configuration it reached collides (it had to go around)
    with pytest.raises(CollisionError):
        checker.check_path(joint_profile(kin.waiting_pose, plan.q_end, planner.limits).positions)
    # without the bar the direct move is taken
    checker.set_world(TABLE)
    assert planner.plan_joint_to_pose(kin.waiting_pose, goal).planner == DIRECT
    checker.close()


def test_a_straight_line_through_an_obstacle_fails_naming_it() -> None:
    kin = arm_kinematics("ur10")
    checker = CollisionChecker(kin.spec)
    planner = MotionPlanner(kin, checker)
    start = planner.plan_joint_to_pose(kin.waiting_pose, approach_pose("ur10")).q_end
    checker.set_world(
        [*TABLE, Obstacle("post", "cylinder", (0.04, 0.3), translation(0.5, -0.2, 0.92))]
    )
    with pytest.raises(CollisionError, match="post") as info:
        planner.plan_line_dp(start, [0.0, 0.3, 0.0])
    assert "post" in info.value.pair
    checker.close()


def test_an_enclosed_goal_ends_within_the_budget() -> None:
    """Three joints; the goal sits inside a closed shell of invalid configurations."""
    goal = np.array([1.0, 1.0, 1.0])

    def valid(q: np.ndarray) -> bool:
        return not 0.3 <= float(np.linalg.norm(q - goal)) <= 0.4

    lower, upper = np.full(3, -2.0), np.full(3, 2.0)
    started = time.perf_counter()
    with pytest.raises(PlanningTimeoutError, match=r"within 0\.30 s"):
        find_detour(valid, np.zeros(3), [goal], lower, upper, budget=0.3)
    assert time.perf_counter() - started < 0.3 + 0.2
    with pytest.raises(NoPathError, match="every goal configuration"):
        inside = goal + np.array([0.35, 0.0, 0.0])
        find_detour(valid, np.zeros(3), [inside], lower, upper, budget=0.3)
    # an open shell is passed
    detour = find_detour(lambda q: True, np.zeros(3), [goal], lower, upper, budget=0.3)
    assert np.allclose(detour.waypoints[[0, -1]], [np.zeros(3), goal])


def test_a_thin_post_between_two_joint_resolution_samples_is_caught_by_the_swept_check() -> None:
    """A 6 mm post that Baxter's hand passes through between two samples 0.02 rad apart: the
    check by joint resolution alone misses it (the fingers move ~3 cm per 0.02 rad in every
    joint), the check that detours get (no point moves more than DETOUR_SWEEP between samples,
    DETOUR_CLEARANCE kept at them) finds it."""
    kin = arm_kinematics("baxter")
    checker = CollisionChecker(kin.spec)
    q0 = np.asarray(kin.waiting_pose, dtype=float)
    q1 = q0 + 0.5 * np.array([1.0, 0.0, -1.0, 1.0, -1.0, 1.0, -1.0])
    path = np.linspace(q0, q1, 26)  # 0.02 rad per step in each moving joint
    post = Obstacle("post", "cylinder", (0.006, 0.3), translation(0.3685, -0.5998, 1.1278))
    checker.set_world([post])
    with pytest.raises(CollisionError, match="post"):
        checker.check_path(path, resolution=0.001)  # the hand does pass through it
    checker.check_path(path, resolution=0.02)  # … between two samples
    with pytest.raises(CollisionError, match="post"):
        checker.check_path(path, clearance=DETOUR_CLEARANCE, sweep=DETOUR_SWEEP)
    # the bound it rests on: no point of the arm moves more than Σ lever_i |Δq_i|
    levers = checker.lever_arms()
    assert levers.shape == (7,) and np.all(np.diff(levers) <= 0.0) and levers[0] < 2.0
    checker.close()


def test_a_path_around_obstacles_passes_its_corners_without_stopping() -> None:
    """The blended timing of a bent joint polyline: shorter than stopping at the corner, through
    the corner configuration, at rest only at the ends, within the velocity limits."""
    kin = arm_kinematics("ur10")
    planner = MotionPlanner(kin, None)
    q0 = np.asarray(kin.waiting_pose, dtype=float)
    corner = q0 + np.array([0.6, -0.3, 0.3, 0.0, 0.2, 0.0])
    waypoints = np.array([q0, corner, corner + np.array([0.4, 0.2, -0.4, 0.1, 0.0, 0.2])])
    blended = planner._blend(waypoints, planner.limits)
    assert blended is not None
    stopped = sum(
        joint_profile(a, b, planner.limits).duration for a, b in itertools.pairwise(waypoints)
    )
    assert blended.duration < 0.95 * stopped
    assert np.allclose(blended.positions[[0, -1]], waypoints[[0, -1]], atol=1e-9)
    assert np.min(np.linalg.norm(blended.positions - corner, axis=1)) < 0.01
    speed = np.linalg.norm(blended.velocities[1:-1], axis=1)
    assert np.all(speed > 1e-3)  # never at rest between the ends
    assert np.all(np.abs(blended.velocities) <= planner.limits.velocity * 1.001)

"""The executor's trajectory maths without a simulator: interpolation, the stop profile and the
tracking check."""

from __future__ import annotations

import numpy as np
import pytest

from schemas.codes import GoalStatus, TrajectoryError
from schemas.trajectory import JointTrajectory, TrajectoryPoint
from services.executor.errors import InvalidTrajectoryError
from services.executor.timed_trajectory import ArmLimits, TimedTrajectory, validate_trajectory
from services.executor.trajectory_follower import (
    TRACKING_LATENCY,
    StopProfile,
    Tolerances,
    TrajectoryExecution,
)

LIMITS = ArmLimits(joints=("a", "b"), lower=np.array([-1.0, -1.0]), upper=np.array([1.0, 1.0]))


def _points(*rows: tuple) -> JointTrajectory:
    """Points from (time, positions, velocities, accelerations) rows for joints a, b."""
    return JointTrajectory(
        joint_names=["a", "b"],
        points=[
            TrajectoryPoint(
                positions=list(q), time_from_start=t, velocities=list(v), accelerations=list(a)
            )
            for t, q, v, a in rows
        ],
    )


@pytest.mark.parametrize("order", ["linear", "cubic", "quintic"])
def test_interpolation_passes_through_the_points(order: str) -> None:
    none: tuple[list[float], ...] = ([], [], [])
    v = none if order == "linear" else ([0.0, 0.0], [0.5, -0.2], [0.0, 0.0])
    a = ([0.0, 0.0], [1.0, 0.3], [0.0, 0.0]) if order == "quintic" else none
    trajectory = _points(
        (0.0, (0.0, 0.0), v[0], a[0]), (1.0, (0.3, 0.1), v[1], a[1]), (2.0, (0.5, 0.5), v[2], a[2])
    )
    timed = validate_trajectory(trajectory, LIMITS, np.zeros(2))
    for t, q in ((0.0, [0.0, 0.0]), (1.0, [0.3, 0.1]), (2.0, [0.5, 0.5])):
        assert timed.sample(t)[0] == pytest.approx(q, abs=1e-12)
    if order == "linear":
        assert timed.sample(0.5)[1] == pytest.approx([0.3, 0.1])
    else:
        assert timed.sample(1.0)[1] == pytest.approx([0.5, -0.2], abs=1e-9)
    if order == "quintic":  # acceleration by finite differences
        h = 1e-5
        acc = (timed.sample(1.0 + h)[1] - timed.sample(1.0 - h)[1]) / (2 * h)
        assert acc == pytest.approx([1.0, 0.3], abs=1e-3)
    assert timed.sample(5.0)[0] == pytest.approx([0.5, 0.5]) and not timed.sample(5.0)[1].any()


def test_late_first_point_starts_from_the_current_joints() -> None:
    timed = validate_trajectory(
        _points((1.0, (0.02, 0.0), [], []), (2.0, (0.5, 0.0), [], [])), LIMITS, np.zeros(2)
    )
    assert timed.times.tolist() == [0.0, 1.0, 2.0]
    assert timed.sample(0.0)[0] == pytest.approx([0.0, 0.0])


def test_stop_profile_respects_the_acceleration_and_jerk_limits() -> None:
    v0 = np.array([1.2, -0.4])
    a_max = np.array([2.0, 4.0])
    j_max = np.array([20.0, 40.0])
    stop = StopProfile(np.zeros(2), v0, a_max, j_max)
    ts = np.linspace(0.0, stop.duration, 2001)
    v = np.array([stop.sample(t)[1] for t in ts])
    acc = np.diff(v, axis=0) / (ts[1] - ts[0])
    assert np.all(np.abs(acc) <= a_max * 1.001)
    jerk = np.abs(np.diff(acc, axis=0)) / (ts[1] - ts[0])
    assert np.all(jerk <= j_max * 1.01)
    assert np.all(np.abs(v) <= np.abs(v0) + 1e-9)
    assert not stop.sample(stop.duration)[1].any()
    # time-optimal: barely longer than a constant deceleration at the limit plus the jerk ramp
    assert stop.duration <= float(np.max(np.abs(v0) / a_max)) + float(np.max(a_max / j_max)) + 1e-6


def test_a_trajectory_beyond_the_velocity_limits_is_refused() -> None:
    """3 rad in 1 ms (a mean speed) or a point's own velocity above the limit: refused,
    naming the joint and the figure; within the limit: accepted."""
    limits = ArmLimits(LIMITS.joints, np.full(2, -4.0), np.full(2, 4.0), np.array([2.0, 1.0]))
    fast = _points((0.0, (0.0, 0.0), [], []), (0.001, (3.0, 0.0), [], []))
    with pytest.raises(InvalidTrajectoryError, match=r"joint 'a': 3 rad in 0\.001 s is 3000 rad/s"):
        validate_trajectory(fast, limits, np.zeros(2))
    quick = _points((0.0, (0.0, 0.0), [0.0, 0.0], []), (1.0, (0.5, 0.5), [0.0, 1.5], []))
    with pytest.raises(InvalidTrajectoryError, match=r"point 1, joint 'b': velocity 1\.5 rad/s"):
        validate_trajectory(quick, limits, np.zeros(2))
    ok = _points((0.0, (0.0, 0.0), [], []), (1.0, (2.0, 1.0), [], []))
    assert validate_trajectory(ok, limits, np.zeros(2)).duration == 1.0


def _follow_blocked(
    timed: TimedTrajectory, dt: float, blocked_at: int
) -> tuple[TrajectoryExecution, int, int]:
    """Follow ``timed`` with joint b stuck at 0.5 rad from step ``blocked_at`` on (joint a on
    its setpoint); the execution, the steps taken and how many times the joints were read."""
    execution = TrajectoryExecution(timed, np.ones(2), Tolerances(), dt, 0.0)
    reads = steps = 0

    def measure() -> list[float]:
        nonlocal reads
        reads += 1
        q = timed.sample(steps * dt)[0]
        return [float(q[0]), 0.5 if steps >= blocked_at else float(q[1])]

    while not execution.done and steps < 1000:
        execution.advance(measure)
        steps += 1
    return execution, steps, reads


@pytest.mark.parametrize("rate", [100.0, 240.0, 1000.0])
def test_a_path_violation_is_noticed_within_the_tracking_latency(rate: float) -> None:
    """The path check runs every few steps (the joints are read on those only); a joint blocked
    at any step ends the execution ABORTED within TRACKING_LATENCY of simulated time, holding
    where the arm was measured."""
    dt = 1.0 / rate
    trajectory = _points((0.0, (0.0, 0.0), (), ()), (2.0, (0.8, -0.8), (), ()))
    timed = validate_trajectory(trajectory, LIMITS, np.zeros(2))
    check_every = 1 + int(TRACKING_LATENCY / dt + 1e-9)
    assert (check_every - 1) * dt <= TRACKING_LATENCY
    for blocked_at in range(10, 10 + check_every):
        execution, steps, reads = _follow_blocked(timed, dt, blocked_at)
        assert execution.status == GoalStatus.ABORTED
        assert execution.result is not None
        assert execution.result.error_code == TrajectoryError.PATH_TOLERANCE_VIOLATED
        assert "'b'" in execution.result.message
        noticed = steps - 1  # the step that aborted
        assert blocked_at <= noticed and (noticed - blocked_at) * dt <= TRACKING_LATENCY
        assert reads == noticed // check_every + 1  # the joints read on the checked steps only
        assert execution.advance(lambda: [0.0, 0.0])[0][1] == 0.5  # holds where it stopped


def test_progress_follows_the_time_and_stays_where_a_cancel_began() -> None:
    """Feedback's progress is the elapsed time over the duration (no step writes it), 1 on
    success, and frozen where a cancel began (it never goes back or on while stopping)."""
    dt = 1.0 / 240.0
    trajectory = _points((0.0, (0.0, 0.0), (), ()), (1.0, (0.2, -0.2), (), ()))
    accel = np.array([5.0, 5.0])

    def follow() -> TrajectoryExecution:
        timed = validate_trajectory(trajectory, LIMITS, np.zeros(2))
        return TrajectoryExecution(timed, accel, Tolerances(), dt, 0.0)

    done = follow()
    last = [[0.0, 0.0]]  # an arm that tracks exactly: measured = the setpoint handed out last
    seen: list[float] = []
    while not done.done and len(seen) < 1000:
        last[0] = done.advance(lambda: last[0])[0]
        feedback = done.feedback()
        assert feedback.progress == pytest.approx(min(feedback.time / 1.0, 1.0), abs=1e-12)
        seen.append(feedback.progress)
    assert done.status == GoalStatus.SUCCEEDED and done.feedback().progress == 1.0
    assert seen == sorted(seen) and len(seen) > 240

    canceled = follow()
    for _ in range(120):
        canceled.advance(lambda: [0.0, 0.0])
    at_cancel = canceled.feedback().progress
    assert at_cancel == pytest.approx(0.5)
    canceled.request_cancel()
    while not canceled.done:
        canceled.advance(lambda: [0.0, 0.0])
        assert canceled.feedback().progress == at_cancel
    assert canceled.status == GoalStatus.CANCELED

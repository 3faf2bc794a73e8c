"""Motion plans for cart_move: joint moves, moves to a tool pose, straight lines, waiting pose.

A :class:`MotionPlanner` ties the pieces together: IK (:mod:`.kinematics`), straight-line paths
(:mod:`.cartesian_path`), ruckig timing (:mod:`.timing`) and, when it has a
:class:`~services.cart_move.collision.CollisionChecker`, a collision check of every plan against
the checker's world. A joint move whose direct profile collides for every goal configuration is
planned around the obstacles (:mod:`.detour`: OMPL's RRTConnect, simplified, timed through
its corners and checked again); straight lines stay straight and fail when they collide. Every plan
starts at a given ``q_start`` (the caller passes the current joints or a plan's end) and is a
:class:`Plan`: sampled times, positions, velocities and accelerations at a uniform step ≤ ``dt``.

Tool poses are poses of ``generic_gripper_frame`` in ``world`` (= ``system_ref_frame``), 4×4.
"""

from __future__ import annotations

import enum
import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from objectgrabber.transforms import Matrix
from services.cart_move.cartesian_path import CartesianPath, plan_line
from services.cart_move.collision import AllowedContacts, CollisionChecker
from services.cart_move.detour import Detour, find_detour
from services.cart_move.errors import (
    CollisionError,
    MotionError,
    NoPathError,
    PlanningTimeoutError,
    UnreachableError,
)
from services.cart_move.kinematics import ArmKinematics, Joints
from services.cart_move.timing import (
    DEFAULT_DT,
    Limits,
    PathDerivatives,
    Trajectory,
    check_speed_factor,
    joint_minimum_times,
    joint_profile,
    minimum_time,
    passing_profile,
    path_profile,
    sample,
    time_rescale,
)
from services.cart_move.world import AttachedObject

FloatArray = NDArray[np.float64]


#: A joint whose own minimum time exceeds every other joint's by this factor leads a line:
#: the line is timed by that joint's travel. Where two joints nearly tie (the UR10's shoulder
#: and elbow on a vertical line, 0.571 / 0.568 s) their rates trade off along the line and the
#: tool travel times it faster (0.591 s against 0.617 s by either joint).
CLEAR_LEAD = 0.95
#: Default time budget of a search around obstacles [s].
DEFAULT_PLANNING_BUDGET = 1.0
#: Distances a search around obstacles keeps from them [m], the largest that start and goal
#: allow (the executed arm lags its plan by millimetres).
DETOUR_MARGINS = (0.015, 0.005, 0.0)
#: Clearance [m] the timed path around obstacles keeps at its checked samples (at most the
#: search's margin), and the farthest any point of the arm moves between two of them [m]: the
#: path then keeps ≥ clearance − sweep / 2 = 1 mm everywhere, more than the executed arm lags
#: (0.2 mm measured on Baxter). Checked by joint resolution alone (0.02 rad), Baxter's fingers
#: passed through a 4 cm bar between two samples (1 of 100 scenes in bench/obstacles.py).
DETOUR_CLEARANCE = 0.006
DETOUR_SWEEP = 0.01
#: Share of the velocity limits at which a path around obstacles passes a corner that it does
#: not turn at (scaled down by the turn; see MotionPlanner._blend).
CORNER_SPEED = 0.5
#: IK restarts looking for more goal configurations before a search around obstacles, asked
#: in batches until one gives a collision-free goal (measured: 40 at once cost ~100 ms of CPU
#: in a third of the UR10's blocked benchmark scenes).
DETOUR_IK_RESTARTS = 40
DETOUR_IK_BATCH = 8
#: The planner name of a plan that moves directly (no search).
DIRECT = "direct"


class PlanKind(enum.StrEnum):
    """What a plan does (the cart_move command that made it)."""

    JOINT = "joint"  # joint move to q_goal
    JOINT_TO_POSE = "joint_to_pose"  # IK, then a joint move
    LINE = "line"  # straight tool line to a pose
    LINE_DP = "line_dp"  # straight tool line by [dx, dy, dz]
    WAITING = "waiting"  # joint move to the waiting pose


@dataclass(frozen=True)
class CollisionQuery:
    """How to check one plan: the held object (if any) and the intended contacts."""

    attached: AttachedObject | None = None
    allowed: AllowedContacts = field(default_factory=AllowedContacts)


#: What a plan is checked against: a query, or a function that gives it when the check is due
#: (cart_move asks the simulator for the scene and computes the path meanwhile); ``None``
#: checks against the checker's world with no held object and no intended contacts.
CollisionSource = CollisionQuery | Callable[[], CollisionQuery] | None


@dataclass(frozen=True)
class Plan:
    """A timed joint trajectory from ``q_start`` to ``q_end`` [rad] and what it is for.

    ``bound`` [s] is the time-optimal lower bound of the motion (minimum rest-to-rest time
    between its end configurations under the same limits, no path constraint).
    """

    kind: PlanKind
    joint_names: tuple[str, ...]
    trajectory: Trajectory
    q_start: Joints
    q_end: Joints
    bound: float
    speed_factor: float = 1.0
    goal_pose: Matrix | None = None
    #: Which planner made the path (:data:`DIRECT` or OMPL's planner) and how long its search
    #: and simplification took [s].
    planner: str = DIRECT
    planning_time: float = 0.0

    @property
    def duration(self) -> float:
        """Total time [s]."""
        return self.trajectory.duration

    @property
    def times(self) -> FloatArray:
        """Sample times from the start [s] (n)."""
        return self.trajectory.times

    @property
    def positions(self) -> FloatArray:
        """Joint positions [rad] (n×dof)."""
        return self.trajectory.positions

    @property
    def velocities(self) -> FloatArray:
        """Joint velocities [rad/s] (n×dof)."""
        return self.trajectory.velocities

    @property
    def accelerations(self) -> FloatArray:
        """Joint accelerations [rad/s²] (n×dof)."""
        return self.trajectory.accelerations


def _stationary(q: Joints, dt: float) -> Trajectory:
    """A single-sample trajectory at ``q`` (nothing to move)."""
    frozen = np.asarray(q, dtype=float)

    def evaluate(times: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        n = times.size
        return np.tile(frozen, (n, 1)), np.zeros((n, frozen.size)), np.zeros((n, frozen.size))

    return sample(evaluate, 0.0, 1.0, dt)


#: The largest excursion past a joint limit [rad] a plan's samples are clamped from.
LIMIT_ROUNDING = 1e-3


class MotionPlanner:
    """Plans the cart_move motions of one robot (not thread-safe: one planning thread)."""

    def __init__(
        self,
        kinematics: ArmKinematics,
        checker: CollisionChecker | None = None,
        dt: float = DEFAULT_DT,
        ik_restarts: int = 8,
        collision_resolution: float = 0.02,
        planning_budget: float = DEFAULT_PLANNING_BUDGET,
    ) -> None:
        """``dt`` [s] sampling step; ``collision_resolution`` [rad] between checked configs;
        ``planning_budget`` [s] the default time a search around obstacles may take."""
        self.planning_budget = planning_budget
        self.kin = kinematics
        self.checker = checker
        self.dt = dt
        self.ik_restarts = ik_restarts
        self.collision_resolution = collision_resolution
        arm = kinematics.spec.arm
        self.limits = Limits.of(arm.velocity_limits, arm.acceleration_limits, arm.jerk_limits)
        self._rng = np.random.default_rng(12345)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The arm's joint names, in plan order."""
        return self.kin.joint_names

    def tool_pose(self, q: Sequence[float] | Joints) -> Matrix:
        """World pose of the tool (``generic_gripper_frame``) at joints ``q`` [rad]."""
        return self.kin.fk(self.kin.check_joints(q, "q"))

    # ------------------------------------------------------------------ checks

    @staticmethod
    def _query(source: CollisionSource) -> CollisionQuery:
        return source() if callable(source) else (source or CollisionQuery())

    def _check(self, positions: FloatArray, source: CollisionSource, what: str) -> None:
        if self.checker is None:
            return
        q = self._query(source)
        try:
            self.checker.check_path(
                positions, q.attached, q.allowed, resolution=self.collision_resolution
            )
        except CollisionError as exc:
            raise CollisionError(f"{what}: {exc}", exc.sample, exc.pair) from exc

    def _keep_within_limits(self, positions: FloatArray) -> None:
        """Clamp samples that a limit-hugging goal or the profile's rounding put just past a
        joint limit (≤ :data:`LIMIT_ROUNDING` [rad]; the executor refuses any point past its
        URDF limits); a path farther out is refused."""
        lower, upper = self.kin.lower, self.kin.upper
        excess = np.maximum(lower - positions, positions - upper).max(axis=0)
        if np.any(excess > LIMIT_ROUNDING):
            j = int(np.argmax(excess))
            raise MotionError(
                f"the path leaves joint {self.joint_names[j]}'s limits "
                f"[{lower[j]:.4f}, {upper[j]:.4f}] rad by {excess[j]:.2g} rad"
            )
        np.clip(positions, lower, upper, out=positions)

    def _plan(
        self,
        kind: PlanKind,
        trajectory: Trajectory,
        q_start: Joints,
        q_end: Joints,
        limits: Limits,
        speed_factor: float,
        goal_pose: Matrix | None = None,
    ) -> Plan:
        self._keep_within_limits(trajectory.positions)
        return Plan(
            kind,
            self.joint_names,
            trajectory,
            np.array(q_start, dtype=float),
            np.array(q_end, dtype=float),
            minimum_time(q_start, q_end, limits),
            speed_factor,
            goal_pose,
        )

    # ------------------------------------------------------------ joint moves

    def plan_joint(
        self,
        q_start: Sequence[float] | Joints,
        q_goal: Sequence[float] | Joints,
        speed_factor: float = 1.0,
        collision: CollisionSource = None,
        kind: PlanKind = PlanKind.JOINT,
        budget: float | None = None,
    ) -> Plan:
        """Jerk-limited, time-synchronised joint move ``q_start`` → ``q_goal`` [rad]; around
        the obstacles when the direct move collides (search within ``budget`` [s], default
        :attr:`planning_budget`)."""
        check_speed_factor(speed_factor)
        q0 = self.kin.check_joints(q_start, "q_start")
        q1 = self.kin.check_joints(q_goal, "q_goal")
        return self._joint_move(q0, [q1], speed_factor, collision, kind, budget)

    def _joint_move(
        self,
        q0: Joints,
        goals: Sequence[Joints],
        speed_factor: float,
        collision: CollisionSource,
        kind: PlanKind,
        budget: float | None,
        more_goals: Callable[[], Sequence[Joints]] | None = None,
    ) -> Plan:
        """The direct move to the first of ``goals`` it reaches without collision, else a
        path around the obstacles to any of them (or of ``more_goals()``, asked batch by batch
        while every one of ``goals`` is itself in collision)."""
        limits = self.limits.scaled(speed_factor)
        failures: list[CollisionError] = []
        for q1 in goals:
            if np.allclose(q0, q1, rtol=0.0, atol=1e-12):
                trajectory = _stationary(q1, self.dt)
            else:
                trajectory = joint_profile(q0, q1, limits, self.dt)
            try:
                self._check(trajectory.positions, collision, _joint_move_name(q1))
            except CollisionError as exc:
                failures.append(exc)
                continue
            return self._plan(kind, trajectory, q0, q1, limits, speed_factor)
        if self.checker is None or not failures:
            raise MotionError("no goal configuration to move to")
        return self._detour(
            q0, goals, speed_factor, collision, kind, budget, failures[0], more_goals
        )

    def _detour(
        self,
        q0: Joints,
        goals: Sequence[Joints],
        speed_factor: float,
        collision: CollisionSource,
        kind: PlanKind,
        budget: float | None,
        direct: CollisionError,
        more_goals: Callable[[], Sequence[Joints]] | None = None,
    ) -> Plan:
        """A path around the obstacles (see :mod:`.detour`), timed and checked again."""
        assert self.checker is not None
        started = time.perf_counter()
        deadline = started + (self.planning_budget if budget is None else budget)
        query = self._query(collision)
        # the largest margin from obstacles that the start and the goal allow
        margins = list(DETOUR_MARGINS)
        margin = margins.pop(0)
        valid = self.checker.validity(query.attached, query.allowed, margin)
        limits = self.limits.scaled(speed_factor)
        targets = [np.asarray(g, dtype=float) for g in goals]
        asks = 0 if more_goals is None else DETOUR_IK_RESTARTS // DETOUR_IK_BATCH
        while True:
            remaining = deadline - time.perf_counter()
            try:
                detour = find_detour(
                    valid, q0, targets, self.kin.lower, self.kin.upper, max(0.0, remaining)
                )
            except NoPathError as exc:
                if margins:
                    margin = margins.pop(0)
                    valid = self.checker.validity(query.attached, query.allowed, margin)
                    continue
                if more_goals is None or asks == 0:
                    raise NoPathError(f"{direct}; {exc}", direct.sample, direct.pair) from exc
                asks -= 1
                targets += [np.asarray(g, dtype=float) for g in more_goals()]
                continue
            try:
                trajectory = self._time_detour(detour, limits, query, min(margin, DETOUR_CLEARANCE))
                break
            except CollisionError as exc:
                # the search checks more coarsely than the final check: search again
                if time.perf_counter() >= deadline:
                    raise PlanningTimeoutError(
                        f"the paths found around the obstacles touch them when checked "
                        f"finely ({exc}), and the planning budget is spent",
                        deadline - started,
                    ) from exc
        q1 = detour.waypoints[-1]
        plan = self._plan(kind, trajectory, q0, q1, limits, speed_factor)
        return replace(plan, planner=detour.planner, planning_time=time.perf_counter() - started)

    def _time_detour(
        self, detour: Detour, limits: Limits, query: CollisionQuery, clearance: float
    ) -> Trajectory:
        """Time the detour through its corners (:meth:`_blend`), else segment by segment, each
        straight in joint space and rest to rest at its time-optimal bound; check it again:
        ``clearance`` [m] from obstacles at samples no point of the arm moves more than
        :data:`DETOUR_SWEEP` between (and at the collision resolution)."""
        assert self.checker is not None
        what = f"path around obstacles to {np.round(detour.waypoints[-1], 4).tolist()}"
        blended = self._blend(detour.waypoints, limits)
        if blended is not None:
            try:
                self._check_detour(blended, query, clearance)
                return blended
            except CollisionError:
                pass  # the corners cut too close: stop at them instead
        segments = [
            _segment_profile(a, b, limits, self.dt) for a, b in itertools.pairwise(detour.waypoints)
        ]
        trajectory = _chain(segments, self.dt)
        try:
            self._check_detour(trajectory, query, clearance)
        except CollisionError as exc:
            raise CollisionError(f"{what}: {exc}", exc.sample, exc.pair) from exc
        return trajectory

    def _check_detour(
        self, trajectory: Trajectory, query: CollisionQuery, clearance: float
    ) -> None:
        assert self.checker is not None
        self.checker.check_path(
            trajectory.positions,
            query.attached,
            query.allowed,
            resolution=self.collision_resolution,
            clearance=clearance,
            sweep=DETOUR_SWEEP,
        )

    def _blend(self, waypoints: FloatArray, limits: Limits) -> Trajectory | None:
        """The polyline timed without stopping at its corners: at each corner the arm passes
        at a velocity along the bisector of the two segments, :data:`CORNER_SPEED` of the
        limits scaled down by how sharply the path turns (none where it turns back); each
        piece one jerk-limited ruckig profile. None when there is no corner, or the result
        leaves the joint limits (the caller then stops at the corners)."""
        if len(waypoints) < 3:
            return None
        directions = np.diff(waypoints, axis=0)
        lengths = np.linalg.norm(directions, axis=1)
        if np.any(lengths <= 1e-9):
            return None
        units = directions / lengths[:, None]
        velocities = [np.zeros(waypoints.shape[1])]
        for u_in, u_out in itertools.pairwise(units):
            bisector = u_in + u_out
            norm = float(np.linalg.norm(bisector))
            turn = 0.5 * (1.0 + float(u_in @ u_out))  # 1 straight on, 0 turning back
            if norm <= 1e-9 or turn <= 0.0:
                velocities.append(np.zeros_like(bisector))
                continue
            bisector /= norm
            speed = CORNER_SPEED * turn / float(np.max(np.abs(bisector) / limits.velocity))
            velocities.append(bisector * speed)
        velocities.append(np.zeros(waypoints.shape[1]))
        parts = [
            passing_profile(a, va, b, vb, limits, self.dt)
            for (a, va), (b, vb) in itertools.pairwise(zip(waypoints, velocities, strict=True))
        ]
        trajectory = _chain(parts, self.dt)
        lower, upper = self.kin.lower, self.kin.upper
        q = trajectory.positions
        if np.any(q < lower - LIMIT_ROUNDING) or np.any(q > upper + LIMIT_ROUNDING):
            return None
        return trajectory

    def plan_waiting(
        self,
        q_start: Sequence[float] | Joints,
        speed_factor: float = 1.0,
        collision: CollisionSource = None,
        budget: float | None = None,
    ) -> Plan:
        """Joint move to the robot's waiting pose."""
        return self.plan_joint(
            q_start, self.kin.waiting_pose, speed_factor, collision, PlanKind.WAITING, budget
        )

    def plan_joint_to_pose(
        self,
        q_start: Sequence[float] | Joints,
        goal: Matrix,
        speed_factor: float = 1.0,
        collision: CollisionSource = None,
        budget: float | None = None,
    ) -> Plan:
        """IK for tool pose ``goal`` (world), then a joint move; the nearest IK solution
        (weighted joint distance from ``q_start``) whose direct move is collision-free wins,
        else a path around the obstacles to any solution (search within ``budget`` [s])."""
        check_speed_factor(speed_factor)
        q0 = self.kin.check_joints(q_start, "q_start")
        solutions = self.kin.ik_solutions(goal, q0, restarts=self.ik_restarts, rng=self._rng)
        try:
            known = [s.q for s in solutions]

            def more() -> list[Joints]:
                # a search may reach solutions the nearest few missed: one more batch of them
                try:
                    found = self.kin.ik_solutions(goal, q0, DETOUR_IK_BATCH, rng=self._rng)
                except UnreachableError:
                    return []
                new = [f.q for f in found if not any(np.allclose(f.q, k) for k in known)]
                known.extend(new)
                return new

            plan = self._joint_move(
                q0, [s.q for s in solutions], speed_factor, collision, PlanKind.JOINT, budget, more
            )
        except NoPathError as exc:
            raise NoPathError(
                f"every joint move to the tool pose collides ({len(solutions)} IK solutions "
                f"tried) and no path around the obstacles exists: {exc}",
                exc.sample,
                exc.pair,
            ) from exc
        return replace(plan, kind=PlanKind.JOINT_TO_POSE, goal_pose=np.array(goal))

    # ---------------------------------------------------------- straight lines

    def plan_line(
        self,
        q_start: Sequence[float] | Joints,
        goal: Matrix,
        speed_factor: float = 1.0,
        collision: CollisionSource = None,
        kind: PlanKind = PlanKind.LINE,
    ) -> Plan:
        """Straight tool line from FK(``q_start``) to tool pose ``goal`` (world)."""
        check_speed_factor(speed_factor)
        q0 = self.kin.check_joints(q_start, "q_start")
        limits = self.limits.scaled(speed_factor)
        start_pose = self.kin.fk(q0)
        if np.allclose(start_pose, goal, rtol=0.0, atol=1e-9):
            return self._plan(kind, _stationary(q0, self.dt), q0, q0, limits, speed_factor, goal)
        path: CartesianPath = plan_line(self.kin, q0, goal)
        p = goal[:3, 3]
        self._check(path.q, collision, f"straight line to ({p[0]:.4f}, {p[1]:.4f}, {p[2]:.4f}) m")
        trajectory = self._time_line(path, limits)
        return self._plan(kind, trajectory, q0, path.q[-1], limits, speed_factor, np.array(goal))

    def _time_line(self, path: CartesianPath, limits: Limits) -> Trajectory:
        """Time a line by one profile of its parameter: the travel of the joint that sets the
        time-optimal bound when that joint leads the others clearly (its line then takes the
        bound), else the tool travel (:meth:`CartesianPath.by_joint_travel`)."""
        own = joint_minimum_times(path.q[0], path.q[-1], limits)
        ranked = np.sort(own)
        if own.size < 2 or ranked[-2] <= CLEAR_LEAD * ranked[-1]:
            by_joint = path.by_joint_travel(int(np.argmax(own)))
            if by_joint is not None:
                path = by_joint
        return path_profile(path.at, path.derivatives(), path.length, limits, self.dt)

    def plan_line_dp(
        self,
        q_start: Sequence[float] | Joints,
        dp: Sequence[float],
        speed_factor: float = 1.0,
        collision: CollisionSource = None,
    ) -> Plan:
        """Straight tool line by ``dp`` = [dx, dy, dz] [m] in world, orientation kept."""
        if len(dp) != 3 or not all(np.isfinite(dp)):
            raise MotionError(f"arm_dp must be 3 finite numbers [dx, dy, dz] m, got {list(dp)}")
        q0 = self.kin.check_joints(q_start, "q_start")
        goal = self.kin.fk(q0)
        goal[:3, 3] += np.asarray(dp, dtype=float)
        return self.plan_line(q0, goal, speed_factor, collision, PlanKind.LINE_DP)

    # ------------------------------------------------------------------ timing

    def rescale(self, plan: Plan, stretch: float) -> Plan:
        """``plan`` slowed down by ``stretch`` (> 1 slower); faster only within the limits."""
        trajectory = time_rescale(plan.trajectory, stretch, self.limits)
        return replace(plan, trajectory=trajectory)


def _joint_move_name(q: Joints) -> str:
    return f"joint move to {np.round(q, 4).tolist()}"


def _segment_profile(a: Joints, b: Joints, limits: Limits, dt: float) -> Trajectory:
    """A rest-to-rest move along the straight joint segment ``a`` → ``b`` [rad]."""
    length = float(np.linalg.norm(b - a))
    if length <= 1e-12:
        return _stationary(b, dt)
    direction = (b - a) / length

    def at(s: FloatArray, derivative: int = 0) -> FloatArray:
        s = np.asarray(s, dtype=float)
        if derivative == 0:
            return a + s[:, None] * direction
        if derivative == 1:
            return np.tile(direction, (s.size, 1))
        return np.zeros((s.size, direction.size))

    ends = np.array([0.0, length])
    deriv = PathDerivatives(ends, at(ends, 1), at(ends, 2), at(ends, 3))
    return path_profile(at, deriv, length, limits, dt)


def _chain(parts: Sequence[Trajectory], dt: float) -> Trajectory:
    """Trajectories run one after the other as one (each at rest where the next starts)."""
    durations = np.array([p.duration for p in parts])
    starts = np.concatenate(([0.0], np.cumsum(durations)))

    def evaluate(times: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        index = np.clip(np.searchsorted(starts, times, side="right") - 1, 0, len(parts) - 1)
        dof = parts[0].positions.shape[1]
        q, qd, qdd = (
            np.empty((times.size, dof)),
            np.empty((times.size, dof)),
            np.empty((times.size, dof)),
        )
        for k, part in enumerate(parts):
            mine = index == k
            if np.any(mine):
                local = np.clip(times[mine] - starts[k], 0.0, part.base_duration)
                q[mine], qd[mine], qdd[mine] = part.evaluate(local)
        return q, qd, qdd

    return sample(evaluate, float(starts[-1]), 1.0, dt)

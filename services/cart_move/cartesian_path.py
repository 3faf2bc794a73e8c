"""Straight-line tool paths: IK at fine steps along the line, checked for joint jumps.

The tool position moves linearly and its orientation by slerp. The path parameter s runs over
[0, L] with L = √(‖Δp‖² + (ρ θ)²) [m] (ρ = :data:`ROTATION_RADIUS` turns a rotation θ into an
equivalent tool travel). Each waypoint's IK is seeded from the previous one, so the joints follow
one continuous branch; a quintic spline through the IK samples gives q(s) and its derivatives for
the timing (:mod:`services.cart_move.timing`). scipy's spline module is imported at the first
path, not with the service (it is ~1 s of a start's CPU here; :data:`WARM_UP` lets the service
import it once it is ready).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from scipy.interpolate import BSpline

from objectgrabber.transforms import Matrix, interpolate, position_error, rotation_error
from services.cart_move.errors import PathNotValidError, UnreachableError
from services.cart_move.kinematics import ArmKinematics, Joints
from services.cart_move.timing import PathDerivatives

FloatArray = NDArray[np.float64]

#: Modules this one imports at its first use, for the service to import once it is ready.
WARM_UP = ("scipy.interpolate",)


def quintic_spline(s: FloatArray, q: FloatArray) -> BSpline:
    """The quintic interpolating spline q(s) through the samples (scipy, imported now)."""
    from scipy.interpolate import make_interp_spline

    return make_interp_spline(s, q, k=5)


#: Largest tool translation [m] and rotation [rad] between two IK waypoints.
STEP_POSITION = 0.005
STEP_ROTATION = math.radians(2.0)
#: Metres of tool travel one radian of tool rotation counts for in the path length [m/rad].
ROTATION_RADIUS = 0.1
#: Largest joint change between two waypoints before the step is examined more finely [rad].
MAX_JOINT_STEP = 0.15
#: Fewest IK intervals of a path (the quintic spline needs ≥ 6 samples).
_MIN_INTERVALS = 5
#: Smallest step of a joint between two samples, as a share of its mean step, for it to serve
#: as the path parameter (:meth:`CartesianPath.by_joint_travel`).
MIN_TRAVEL_STEP_SHARE = 0.5
#: Sub-steps used to tell a fast but continuous joint motion from a jump between branches.
_SUBSTEPS = 4


@dataclass(frozen=True)
class CartesianPath:
    """A straight tool line: IK samples ``q`` (n×dof) at path parameters ``s`` [m] (tool
    travel; [rad] for a joint-travel parameter, :meth:`by_joint_travel`)."""

    start_pose: Matrix
    goal_pose: Matrix
    s: FloatArray
    q: FloatArray
    spline: BSpline

    @property
    def length(self) -> float:
        """Path-parameter length L [m]."""
        return float(self.s[-1])

    def at(self, s: FloatArray, derivative: int = 0) -> FloatArray:
        """q(s) or its ``derivative``-th derivative w.r.t. s at path parameters ``s`` (n×dof)."""
        return np.asarray(self.spline(np.asarray(s, dtype=float), nu=derivative), dtype=float)

    def derivatives(self, per_interval: int = 8) -> PathDerivatives:
        """Dense samples of q', q'', q''' (``per_interval`` per IK interval) for the timing."""
        n = max(2, (self.s.size - 1) * per_interval + 1)
        s = np.linspace(0.0, self.length, n)
        return PathDerivatives(s, self.at(s, 1), self.at(s, 2), self.at(s, 3))

    def by_joint_travel(self, joint: int) -> CartesianPath | None:
        """The same IK samples with joint ``joint``'s travel |q_j − q_j(0)| [rad] as the path
        parameter, or None unless that joint moves one way, never nearly still, between every
        two samples (elsewhere the other joints' rates per radian of it would blow up).

        Timed by one profile of its parameter, a path runs each joint as the profile runs the
        parameter, scaled by dq/du. With the joint that sets the time-optimal bound as the
        parameter, that joint moves exactly as in its own fastest rest-to-rest move, so the line
        can reach the bound; the tool-length parameter makes a line 3–4 % slower when the
        joints' rates per metre vary along it. Where two joints nearly tie and their rates
        trade off along the line, the tool-length parameter stays the faster.
        """
        steps = np.diff(self.q[:, joint])
        mean = float(np.mean(np.abs(steps)))
        if mean <= 0.0 or np.any(np.sign(steps) != np.sign(steps[0])):
            return None
        if float(np.min(np.abs(steps))) < MIN_TRAVEL_STEP_SHARE * mean:
            return None
        u = np.concatenate(([0.0], np.cumsum(np.abs(steps))))
        spline = quintic_spline(u, self.q)
        return CartesianPath(self.start_pose, self.goal_pose, u, self.q, spline)


def path_length(start: Matrix, goal: Matrix) -> float:
    """Path-parameter length L [m] of the straight line from ``start`` to ``goal``."""
    return math.hypot(position_error(start, goal), ROTATION_RADIUS * rotation_error(start, goal))


def _limit_note(kin: ArmKinematics, q: object) -> str:
    if q is None:
        return ""
    arr = np.asarray(q, dtype=float)
    at_limit = [
        f"{kin.joint_names[i]} at {'lower' if arr[i] - kin.lower[i] < 1e-3 else 'upper'} limit "
        f"{arr[i]:.4f} rad"
        for i in range(kin.dof)
        if min(arr[i] - kin.lower[i], kin.upper[i] - arr[i]) < 1e-3
    ]
    return f" (joint limit: {', '.join(at_limit)})" if at_limit else ""


def _solve(
    kin: ArmKinematics, pose: Matrix, history: list[Joints], index: int, total: int
) -> Joints:
    """IK of waypoint ``index`` seeded by extrapolating the last two waypoints' joints."""
    seed = history[-1]
    if len(history) >= 2:
        seed = np.clip(2.0 * history[-1] - history[-2], kin.lower, kin.upper)
    try:
        return kin.ik_local(pose, seed)
    except UnreachableError as exc:
        p = pose[:3, 3]
        raise PathNotValidError(
            f"straight line: waypoint {index} of {total} at ({p[0]:.4f}, {p[1]:.4f}, {p[2]:.4f}) "
            f"m is unreachable from the previous one{_limit_note(kin, exc.best_q)}: {exc}",
            waypoint=index,
        ) from exc


def plan_line(
    kin: ArmKinematics,
    q_start: Joints,
    goal: Matrix,
    step_position: float = STEP_POSITION,
    step_rotation: float = STEP_ROTATION,
    max_joint_step: float = MAX_JOINT_STEP,
) -> CartesianPath:
    """The straight tool line from FK(``q_start``) to ``goal`` (world) as IK samples.

    Raises :class:`PathNotValidError` (with ``waypoint``) when a waypoint is unreachable or the
    joints would jump between two waypoints (a change of IK branch rather than a motion).
    """
    start = kin.fk(q_start)
    dist, angle = position_error(start, goal), rotation_error(start, goal)
    length = path_length(start, goal)
    if length <= 0.0:
        raise PathNotValidError("straight line of zero length: the tool is already at the goal")
    intervals = max(
        _MIN_INTERVALS, math.ceil(dist / step_position), math.ceil(angle / step_rotation)
    )
    fractions = list(np.linspace(0.0, 1.0, intervals + 1))
    poses = interpolate(start, goal, fractions)
    qs: list[Joints] = [np.asarray(q_start, dtype=float)]
    out_fractions: list[float] = [0.0]
    for i in range(1, intervals + 1):
        q = _solve(kin, poses[i], qs, i, intervals)
        step = np.abs(q - qs[-1])
        if float(np.max(step)) > max_joint_step:
            # Finer sub-steps: a continuous motion shrinks with the step, a branch jump does not.
            sub_f = np.linspace(fractions[i - 1], fractions[i], _SUBSTEPS + 1)[1:]
            sub_poses = interpolate(start, goal, sub_f)
            seed = qs[-1]
            for f, pose in zip(sub_f, sub_poses, strict=True):
                q_sub = _solve(kin, pose, [seed], i, intervals)
                jump = np.abs(q_sub - seed)
                worst = int(np.argmax(jump))
                if jump[worst] > max_joint_step / 2.0:
                    raise PathNotValidError(
                        f"straight line: joint {kin.joint_names[worst]} jumps "
                        f"{jump[worst]:.3f} rad near waypoint {i} of {intervals} (a "
                        f"{dist / intervals / _SUBSTEPS * 1e3:.2f} mm sub-step), expected ≤ "
                        f"{max_joint_step / 2.0:.3f} rad: the line crosses a singularity or "
                        "changes IK branch",
                        waypoint=i,
                    )
                qs.append(q_sub)
                out_fractions.append(float(f))
                seed = q_sub
            continue
        qs.append(q)
        out_fractions.append(float(fractions[i]))
    s = np.asarray(out_fractions) * length
    q_arr = np.stack(qs)
    spline = quintic_spline(s, q_arr)
    return CartesianPath(start, goal, s, q_arr, spline)

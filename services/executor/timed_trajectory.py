"""A validated joint trajectory that can be sampled at any time.

:func:`validate_trajectory` checks a :class:`schemas.trajectory.JointTrajectory` against the arm
(joint names, finite numbers, increasing times, URDF position limits, velocity limits, start
close to the current joints) and raises :class:`InvalidTrajectoryError` naming the joint and the
point index. The result, :class:`TimedTrajectory`, interpolates between the timed points the
way ROS' joint_trajectory_controller does: linear when the points carry positions only, cubic
Hermite with velocities, quintic with velocities and accelerations.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from schemas.trajectory import JointTrajectory
from services.executor.errors import InvalidJointsError, InvalidTrajectoryError

FloatArray = NDArray[np.float64]

#: How far [rad] the first point may be from the current joints.
START_TOLERANCE = 0.05
#: Slack [rad] on the URDF position limits (rounding in planners).
LIMIT_SLACK = 1e-6
#: Share of a joint's velocity limit a trajectory may ask (planners time to 99 % of it and
#: sample the timing; a point's velocity or a segment's mean speed above this is refused).
VELOCITY_SLACK = 1.05


@dataclass(frozen=True)
class ArmLimits:
    """The arm's joints in order, with URDF position limits [rad] (``lower > upper``: none)
    and velocity limits [rad/s] (empty: none)."""

    joints: tuple[str, ...]
    lower: FloatArray
    upper: FloatArray
    velocity: FloatArray = field(default_factory=lambda: np.zeros(0))


class TimedTrajectory:
    """Piecewise polynomial through timed knots, for the joints ``indices`` of the arm.

    ``times`` [s] start at 0 (the current state is prepended when the first point comes later);
    ``coefficients[k, j]`` are the polynomial coefficients (lowest order first) of segment ``k``
    of joint ``j`` in the time since the segment's start.
    """

    def __init__(
        self,
        indices: Sequence[int],
        names: Sequence[str],
        times: FloatArray,
        positions: FloatArray,
        velocities: FloatArray | None,
        accelerations: FloatArray | None,
    ) -> None:
        self.indices = np.asarray(indices, dtype=np.intp)
        self.names = tuple(names)
        self.times = times
        self.final = positions[-1].copy()
        self.coefficients = _coefficients(times, positions, velocities, accelerations)
        order = self.coefficients.shape[2]
        self._knots = times.tolist()  # bisect on a list: faster than numpy for one value
        # (floats: the same pow() calls as with integers, without casting them on every call)
        self._exponents = np.arange(order, dtype=float)
        self._derivative_factors = np.arange(1, order, dtype=float)

    @property
    def duration(self) -> float:
        """Time from start to the last point [s]."""
        return float(self.times[-1])

    def sample(self, t: float) -> tuple[FloatArray, FloatArray]:
        """Desired positions [rad] and velocities [rad/s] at ``t`` [s] since start (held after)."""
        if t >= self.times[-1]:
            return self.final.copy(), np.zeros_like(self.final)
        t = max(t, 0.0)
        k = bisect.bisect_right(self._knots, t) - 1
        k = min(max(k, 0), len(self.coefficients) - 1)
        tau = t - self._knots[k]
        c = self.coefficients[k]
        q = c @ (tau**self._exponents)
        v = c[:, 1:] @ (self._derivative_factors * tau ** self._exponents[:-1])
        return q, v

    def sample_grid(self, dt: float, span: float = math.inf) -> tuple[FloatArray, FloatArray]:
        """Positions [rad] and velocities [rad/s] at t = k·dt for k = 0 … until past the end,
        or the first ``span`` [s] (rows), held at the last point after it: :meth:`sample` for
        every physics step at once, so a step only looks its setpoint up."""
        steps = int(np.ceil(min(self.duration, span) / dt)) + 1
        t = np.arange(steps) * dt
        # (np.minimum / np.maximum rather than np.clip, whose integer path looks the dtype's
        # limits up on every call: a third of an acceptance's CPU)
        k = np.searchsorted(self.times, t, side="right") - 1
        k = np.minimum(np.maximum(k, 0), len(self.coefficients) - 1)
        tau = t - self.times[k]
        c = self.coefficients[k]  # steps × joints × order
        powers = tau[:, None] ** self._exponents  # (once: the velocities use the lower ones)
        q = np.einsum("sjo,so->sj", c, powers)
        factors = self._derivative_factors * powers[:, :-1]
        v = np.einsum("sjo,so->sj", c[:, :, 1:], factors)
        after = t >= self.times[-1]
        q[after] = self.final
        v[after] = 0.0
        return q, v


def _coefficients(
    times: FloatArray, q: FloatArray, v: FloatArray | None, a: FloatArray | None
) -> FloatArray:
    """Quintic-sized coefficient array (segments, joints, 6) for the knots."""
    dt = np.diff(times)[:, None]
    h = q[1:] - q[:-1]
    coefficients = np.zeros((len(dt), q.shape[1], 6))
    coefficients[:, :, 0] = q[:-1]
    if v is None:
        coefficients[:, :, 1] = h / dt
        return coefficients
    v0, v1 = v[:-1], v[1:]
    if a is None:
        coefficients[:, :, 1] = v0
        coefficients[:, :, 2] = (3 * h - (2 * v0 + v1) * dt) / dt**2
        coefficients[:, :, 3] = (-2 * h + (v0 + v1) * dt) / dt**3
        return coefficients
    a0, a1 = a[:-1], a[1:]
    coefficients[:, :, 1] = v0
    coefficients[:, :, 2] = a0 / 2
    coefficients[:, :, 3] = (20 * h - (8 * v1 + 12 * v0) * dt - (3 * a0 - a1) * dt**2) / (2 * dt**3)
    coefficients[:, :, 4] = (-30 * h + (14 * v1 + 16 * v0) * dt + (3 * a0 - 2 * a1) * dt**2) / (
        2 * dt**4
    )
    coefficients[:, :, 5] = (12 * h - 6 * (v1 + v0) * dt + (a1 - a0) * dt**2) / (2 * dt**5)
    return coefficients


def _check_joints(names: Sequence[str], limits: ArmLimits) -> list[int]:
    if not names:
        raise InvalidJointsError(
            f"the trajectory names no joints; arm joints: {', '.join(limits.joints)}"
        )
    indices = []
    for name in names:
        if name not in limits.joints:
            raise InvalidJointsError(
                f"unknown joint {name!r}; arm joints: {', '.join(limits.joints)}"
            )
        if names.count(name) > 1:
            raise InvalidJointsError(
                f"joint {name!r} is named {names.count(name)} times in "
                "joint_names; name each joint once"
            )
        indices.append(limits.joints.index(name))
    return indices


def _check_values(kind: str, values: Sequence[float], index: int, names: Sequence[str]) -> None:
    if len(values) != len(names):
        raise InvalidTrajectoryError(
            f"point {index} has {len(values)} {kind}, expected "
            f"{len(names)} (one per joint in joint_names)"
        )
    for name, value in zip(names, values, strict=True):
        if not math.isfinite(value):
            raise InvalidTrajectoryError(
                f"point {index}, joint {name!r}: {kind[:-1]} is {value}; expected a finite number"
            )


def _optional_block(
    kind: str, trajectory: JointTrajectory, names: Sequence[str]
) -> FloatArray | None:
    """The velocities or accelerations of all points, or None when no point carries them."""
    given = [len(getattr(p, kind)) > 0 for p in trajectory.points]
    if not any(given):
        return None
    missing = given.index(False) if not all(given) else -1
    if missing >= 0:
        first = given.index(True)
        raise InvalidTrajectoryError(
            f"point {first} has {kind} but point {missing} has none: "
            f"give {kind} for every point or for none"
        )
    for i, point in enumerate(trajectory.points):
        _check_values(kind, getattr(point, kind), i, names)
    return np.array([getattr(p, kind) for p in trajectory.points], dtype=float)


def _check_speed(
    names: Sequence[str],
    indices: Sequence[int],
    times: FloatArray,
    positions: FloatArray,
    velocities: FloatArray | None,
    limits: ArmLimits,
) -> None:
    """Refuse a point velocity or a segment's mean speed beyond the joint's velocity limit."""
    if limits.velocity.size == 0:
        return
    limit: FloatArray = limits.velocity[np.asarray(indices, dtype=np.intp)]
    allowed = limit * VELOCITY_SLACK
    # (each search for the worst joint runs only when some joint is beyond its limit: the
    # answer is the same, the usual trajectory pays one comparison)
    if velocities is not None and bool((np.abs(velocities) > allowed).any()):
        i, j = (
            int(k)
            for k in np.unravel_index(np.argmax(np.abs(velocities) / allowed), velocities.shape)
        )
        if abs(velocities[i, j]) > allowed[j]:
            raise InvalidTrajectoryError(
                f"point {i}, joint {names[j]!r}: velocity {velocities[i, j]:.4g} rad/s exceeds "
                f"its limit {limit[j]:.4g} rad/s"
            )
    if len(times) < 2:
        return
    step = np.abs(np.diff(positions, axis=0))
    dt = np.diff(times)
    speed = step / dt[:, None]
    if not bool((speed > allowed).any()):
        return
    i, j = (int(k) for k in np.unravel_index(np.argmax(speed / allowed), speed.shape))
    if speed[i, j] > allowed[j]:
        raise InvalidTrajectoryError(
            f"points {i}-{i + 1}, joint {names[j]!r}: {step[i, j]:.4g} rad in {dt[i]:.4g} s "
            f"is {speed[i, j]:.4g} rad/s, beyond its limit {limit[j]:.4g} rad/s"
        )


def validate_trajectory(
    trajectory: JointTrajectory,
    limits: ArmLimits,
    current: FloatArray,
    start_tolerance: float = START_TOLERANCE,
) -> TimedTrajectory:
    """Check ``trajectory`` against the arm and its ``current`` joints [rad]; raise
    :class:`InvalidTrajectoryError` (or :class:`InvalidJointsError`) naming the joint and point."""
    names = list(trajectory.joint_names)
    indices = _check_joints(names, limits)
    points = trajectory.points
    if not points:
        raise InvalidTrajectoryError("the trajectory has no points; expected at least one")
    previous = -math.inf
    for i, point in enumerate(points):
        _check_values("positions", point.positions, i, names)
        t = point.time_from_start
        if not math.isfinite(t) or t < 0.0:
            raise InvalidTrajectoryError(
                f"point {i}: time_from_start is {t} s; expected a finite time >= 0"
            )
        if t <= previous:
            raise InvalidTrajectoryError(
                f"point {i}: time_from_start {t} s is not after point "
                f"{i - 1}'s {previous} s; times must increase strictly"
            )
        previous = t
        for name, j, value in zip(names, indices, point.positions, strict=True):
            lo, hi = limits.lower[j], limits.upper[j]
            if lo <= hi and not lo - LIMIT_SLACK <= value <= hi + LIMIT_SLACK:
                raise InvalidTrajectoryError(
                    f"point {i}, joint {name!r}: position {value:.6g} rad "
                    f"is outside the URDF limits [{lo:.6g}, {hi:.6g}] rad"
                )
    velocities = _optional_block("velocities", trajectory, names)
    accelerations = _optional_block("accelerations", trajectory, names)
    if accelerations is not None and velocities is None:
        raise InvalidTrajectoryError(
            "the points have accelerations but no velocities; give "
            "velocities too (quintic interpolation needs both)"
        )
    positions = np.array([p.positions for p in points], dtype=float)
    times = np.array([p.time_from_start for p in points], dtype=float)
    _check_speed(names, indices, times, positions, velocities, limits)
    start = current[indices]
    for name, q0, now in zip(names, positions[0], start, strict=True):
        if abs(q0 - now) > start_tolerance:
            raise InvalidTrajectoryError(
                f"point 0, joint {name!r}: position {q0:.6g} rad is {abs(q0 - now):.4g} rad from "
                f"the current {now:.6g} rad (start tolerance {start_tolerance} rad); start the "
                "trajectory at the current joints"
            )
    if times[0] > 0.0:  # interpolate from the current state, at rest
        times = np.concatenate([[0.0], times])
        positions = np.vstack([start, positions])
        zeros = np.zeros((1, len(names)))
        velocities = None if velocities is None else np.vstack([zeros, velocities])
        accelerations = None if accelerations is None else np.vstack([zeros, accelerations])
    elif len(times) == 1:  # a single point at t = 0: a zero-length hold
        times = np.array([0.0, 1e-9])
        positions = np.vstack([positions, positions])
        velocities = None if velocities is None else np.zeros((2, len(names)))
        accelerations = None if accelerations is None else np.zeros((2, len(names)))
    return TimedTrajectory(indices, names, times, positions, velocities, accelerations)

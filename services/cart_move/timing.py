"""Jerk-limited timing with ruckig: joint-space profiles, straight-line paths, time bounds.

ruckig's PyPI version computes state-to-state trajectories only (no intermediate waypoints), so:

* a joint-space move is one time-synchronised multi-joint rest-to-rest profile;
* a straight-line Cartesian move is one profile of its path parameter s ∈ [0, L], with limits on
  ṡ, s̈ and s⃛ derived from the path's derivatives q'(s), q''(s), q'''(s) (chain rule
  q̇ = q' ṡ, q̈ = q'' ṡ² + q' s̈, q⃛ = q''' ṡ³ + 3 q'' ṡ s̈ + q' s⃛) so that every joint stays within
  its velocity, acceleration and jerk limit everywhere on the path.

``speed_factor`` f scales velocity by f, acceleration by f² and jerk by f³: every duration is
divided by f exactly. Trajectories are sampled at a uniform step ≤ ``dt`` from their analytic
profile, which they keep, so :func:`time_rescale` resamples rather than interpolates.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import ruckig
from numpy.typing import NDArray

from services.cart_move.errors import TimingError

FloatArray = NDArray[np.float64]
#: Evaluates an unscaled profile at times [s] → positions, velocities, accelerations (n×dof).
Evaluator = Callable[[FloatArray], tuple[FloatArray, FloatArray, FloatArray]]

#: Default sampling step of planned trajectories [s].
DEFAULT_DT = 0.01
_OK = (ruckig.Result.Working, ruckig.Result.Finished)
#: Fractions of the largest ṡ, and of the largest s̈ it leaves, tried by :func:`path_limits`.
_SPLIT_VELOCITY = (1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2, 0.1)
_SPLIT_ACCELERATION = (1.0, 0.85, 0.7, 0.55, 0.4, 0.25)
#: Samples of a timed path checked against the joint limits by :func:`_time_compression`.
_CHECK_SAMPLES = 400
#: Share of each joint limit a compressed path profile may reach (the check is on samples).
_COMPRESSION_MARGIN = 0.99


@dataclass(frozen=True)
class Limits:
    """Per-joint velocity [rad/s], acceleration [rad/s²] and jerk [rad/s³] limits."""

    velocity: FloatArray
    acceleration: FloatArray
    jerk: FloatArray

    @classmethod
    def of(
        cls, velocity: Sequence[float], acceleration: Sequence[float], jerk: Sequence[float]
    ) -> Limits:
        """Limits from three equally long sequences of positive numbers."""
        lim = cls(
            np.asarray(velocity, dtype=float),
            np.asarray(acceleration, dtype=float),
            np.asarray(jerk, dtype=float),
        )
        sizes = {lim.velocity.size, lim.acceleration.size, lim.jerk.size}
        if len(sizes) != 1:
            raise TimingError(f"limits of unequal sizes {sorted(sizes)}, expected one size")
        for name in ("velocity", "acceleration", "jerk"):
            values = getattr(lim, name)
            if not np.all(np.isfinite(values)) or np.any(values <= 0):
                raise TimingError(f"{name} limits must be positive and finite, got {values}")
        return lim

    def scaled(self, speed_factor: float) -> Limits:
        """Limits for ``speed_factor`` f: velocity·f, acceleration·f², jerk·f³."""
        check_speed_factor(speed_factor)
        f = float(speed_factor)
        return Limits(self.velocity * f, self.acceleration * f**2, self.jerk * f**3)


def check_speed_factor(speed_factor: float) -> None:
    """Raise :class:`TimingError` unless 0 < ``speed_factor`` ≤ 1 (a fraction of the limits)."""
    if not math.isfinite(speed_factor) or not 0.0 < speed_factor <= 1.0:
        raise TimingError(f"speed_factor must be in (0, 1], got {speed_factor}")


@dataclass(frozen=True)
class Trajectory:
    """A timed trajectory sampled at uniform ``times`` [s] (n), with n×dof arrays [rad, /s, /s²].

    ``evaluate`` is the unstretched analytic profile; sample i is ``evaluate(times[i] / stretch)``
    with velocities divided by ``stretch`` and accelerations by ``stretch``².
    """

    times: FloatArray
    positions: FloatArray
    velocities: FloatArray
    accelerations: FloatArray
    evaluate: Evaluator = field(repr=False)
    base_duration: float
    stretch: float = 1.0
    dt: float = DEFAULT_DT

    @property
    def duration(self) -> float:
        """Total time [s]."""
        return self.base_duration * self.stretch


def sample(
    evaluate: Evaluator, base_duration: float, stretch: float = 1.0, dt: float = DEFAULT_DT
) -> Trajectory:
    """Sample ``evaluate`` (stretched in time by ``stretch``) at a uniform step ≤ ``dt`` [s]."""
    if not dt > 0:
        raise TimingError(f"sampling step dt must be positive, got {dt}")
    duration = base_duration * stretch
    if duration > 0.0:
        times = np.linspace(0.0, duration, max(1, math.ceil(duration / dt - 1e-9)) + 1)
    else:
        times = np.zeros(1)  # nothing to move: one sample
    q, qd, qdd = evaluate(times / stretch)
    return Trajectory(
        times, q, qd / stretch, qdd / stretch**2, evaluate, base_duration, stretch, dt
    )


def time_rescale(
    trajectory: Trajectory, stretch: float, limits: Limits | None = None
) -> Trajectory:
    """``trajectory`` slowed down by ``stretch`` (> 1 slower, < 1 faster), resampled.

    With ``limits``, a faster result that would exceed a velocity, acceleration or jerk limit raises
    :class:`TimingError` naming the smallest stretch that fits.
    """
    if not math.isfinite(stretch) or stretch <= 0:
        raise TimingError(f"time_scale_stretch_factor must be positive and finite, got {stretch}")
    total = trajectory.stretch * stretch
    if limits is not None and total < 1.0:
        k = trajectory.stretch
        v = float(np.max(np.abs(trajectory.velocities) * k / limits.velocity))
        a = float(np.max(np.abs(trajectory.accelerations) * k**2 / limits.acceleration))
        j = 0.0
        if trajectory.times.size > 1:
            h = float(trajectory.times[1] - trajectory.times[0])
            jerk = np.abs(np.diff(trajectory.accelerations, axis=0)) / h
            j = float(np.max(jerk * k**3 / limits.jerk))
        needed = max(v, math.sqrt(a), j ** (1.0 / 3.0))
        if total < needed - 1e-9:
            raise TimingError(
                f"time_scale_stretch_factor {stretch} would exceed the joint limits: this "
                f"plan takes a stretch ≥ {needed / trajectory.stretch:.4f} (unstretched, its "
                f"peaks are {v:.3f} of the velocity, {a:.3f} of the acceleration and {j:.3f} "
                "of the jerk limits)"
            )
    return sample(trajectory.evaluate, trajectory.base_duration, total, trajectory.dt)


# ------------------------------------------------------------------------ joint-space moves


def _rest_to_rest(
    start: FloatArray,
    goal: FloatArray,
    limits: Limits,
    start_velocity: FloatArray | None = None,
    goal_velocity: FloatArray | None = None,
) -> tuple[ruckig.Trajectory, int]:
    """One time-synchronised ruckig profile ``start`` → ``goal``, at rest at both ends unless
    ``start_velocity`` / ``goal_velocity`` [rad/s] are given (accelerations zero)."""
    dof = int(start.size)
    if goal.size != dof or limits.velocity.size != dof:
        raise TimingError(
            f"start has {dof} joints, goal {goal.size}, limits {limits.velocity.size}: "
            "expected the same number"
        )
    rest = [0.0] * dof
    otg = ruckig.Ruckig(dof)
    inp = ruckig.InputParameter(dof)
    inp.current_position = start.tolist()
    inp.current_velocity = rest if start_velocity is None else start_velocity.tolist()
    inp.current_acceleration = rest
    inp.target_position = goal.tolist()
    inp.target_velocity = rest if goal_velocity is None else goal_velocity.tolist()
    inp.target_acceleration = rest
    inp.max_velocity = limits.velocity.tolist()
    inp.max_acceleration = limits.acceleration.tolist()
    inp.max_jerk = limits.jerk.tolist()
    inp.synchronization = ruckig.Synchronization.Time
    traj = ruckig.Trajectory(dof)
    result = _calculate(otg, inp, traj)
    if result not in _OK:
        raise TimingError(f"ruckig could not time the move {start} → {goal}: {result}")
    return traj, dof


def _calculate(otg: ruckig.Ruckig, inp: ruckig.InputParameter, traj: ruckig.Trajectory) -> object:
    """ruckig's result, or a TimingError for the codes its Python binding cannot name (e.g.
    -101: the trajectory would be longer than ruckig's limit, about 2 h)."""
    try:
        return otg.calculate(inp, traj)
    except ValueError as exc:
        raise TimingError(f"ruckig refused the move: {exc} (too slow a speed factor?)") from exc


def _ruckig_evaluator(traj: ruckig.Trajectory, dof: int) -> Evaluator:
    def evaluate(times: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        n = times.size
        q, qd, qdd = np.empty((n, dof)), np.empty((n, dof)), np.empty((n, dof))
        for i, t in enumerate(times):
            q[i], qd[i], qdd[i] = traj.at_time(float(t))
        return q, qd, qdd

    return evaluate


def joint_profile(
    start: Sequence[float] | FloatArray,
    goal: Sequence[float] | FloatArray,
    limits: Limits,
    dt: float = DEFAULT_DT,
) -> Trajectory:
    """Time-synchronised jerk-limited rest-to-rest move ``start`` → ``goal`` [rad]."""
    q0 = np.asarray(start, dtype=float)
    q1 = np.asarray(goal, dtype=float)
    traj, dof = _rest_to_rest(q0, q1, limits)
    return sample(_ruckig_evaluator(traj, dof), float(traj.duration), 1.0, dt)


def passing_profile(
    start: FloatArray,
    start_velocity: FloatArray,
    goal: FloatArray,
    goal_velocity: FloatArray,
    limits: Limits,
    dt: float = DEFAULT_DT,
) -> Trajectory:
    """Time-synchronised jerk-limited move from ``start`` at ``start_velocity`` to ``goal`` at
    ``goal_velocity`` [rad, rad/s], zero acceleration at both ends (a segment of a path that
    passes its corners without stopping; between them the joints need not move in a straight
    line, so the caller checks the result)."""
    traj, dof = _rest_to_rest(start, goal, limits, start_velocity, goal_velocity)
    return sample(_ruckig_evaluator(traj, dof), float(traj.duration), 1.0, dt)


def minimum_time(
    start: Sequence[float] | FloatArray, goal: Sequence[float] | FloatArray, limits: Limits
) -> float:
    """Time-optimal lower bound [s]: the slowest joint's own minimum rest-to-rest time."""
    q0 = np.asarray(start, dtype=float)
    q1 = np.asarray(goal, dtype=float)
    if np.allclose(q0, q1, atol=1e-12, rtol=0.0):
        return 0.0
    return float(np.max(joint_minimum_times(q0, q1, limits)))


def joint_minimum_times(
    start: Sequence[float] | FloatArray, goal: Sequence[float] | FloatArray, limits: Limits
) -> FloatArray:
    """Each joint's own minimum rest-to-rest time [s] (the largest is the time-optimal bound)."""
    traj, _ = _rest_to_rest(np.asarray(start, dtype=float), np.asarray(goal, dtype=float), limits)
    return np.asarray(traj.independent_min_durations, dtype=float)


# ---------------------------------------------------------------- path-parameter timing


@dataclass(frozen=True)
class PathDerivatives:
    """Samples of a path q(s) and its derivatives at ``s`` [m]: q' [rad/m], q'' , q'''."""

    s: FloatArray
    d1: FloatArray
    d2: FloatArray
    d3: FloatArray


@dataclass(frozen=True)
class PathLimits:
    """Limits on the path parameter: ṡ [m/s], s̈ [m/s²], s⃛ [m/s³]."""

    velocity: float
    acceleration: float
    jerk: float


class _PathBudget:
    """The joint-limit budget along a path, as arrays ready for many candidate s-limits."""

    def __init__(self, deriv: PathDerivatives, limits: Limits) -> None:
        d1, d2, d3 = np.abs(deriv.d1), np.abs(deriv.d2), np.abs(deriv.d3)
        moving = d1 > 1e-12
        self.inv_d1 = np.where(moving, 1.0 / np.where(moving, d1, 1.0), 0.0)
        self.moving = moving
        self.d2, self.d3 = d2, d3
        self.a, self.j = limits.acceleration, limits.jerk
        ratio = np.where(moving, limits.velocity * self.inv_d1, np.inf)
        self.v_max = float(np.min(ratio))

    def largest_accelerations(self, v: FloatArray) -> FloatArray:
        """For each ṡ of ``v`` (k), the largest s̈ with |q''| ṡ² + |q'| s̈ ≤ a everywhere
        (0: that ṡ is too fast)."""
        room = self.a - self.d2 * (v**2)[:, None, None]
        return self._largest(room)

    def largest_jerks(self, v: FloatArray, a: FloatArray) -> FloatArray:
        """For each pair (ṡ, s̈) of ``v`` and ``a`` (k each), the largest s⃛ with
        |q'''| ṡ³ + 3 |q''| ṡ s̈ + |q'| s⃛ ≤ j everywhere (0: none)."""
        room = self.j - self.d3 * (v**3)[:, None, None] - 3.0 * self.d2 * (v * a)[:, None, None]
        return self._largest(room)

    def _largest(self, room: FloatArray) -> FloatArray:
        """min over the path of room / |q'| for moving joints, per candidate (k×n×dof → k);
        0 where some joint has no room left."""
        k = room.shape[0]
        feasible = room.reshape(k, -1).min(axis=1) > 0.0
        ratio = np.where(self.moving, room * self.inv_d1, np.inf).reshape(k, -1).min(axis=1)
        return np.where(feasible, ratio, 0.0)


class _OneDof:
    """A reusable 1-DOF rest-to-rest ruckig problem s: 0 → ``length`` (the s-limit search)."""

    def __init__(self, length: float) -> None:
        self.otg = ruckig.Ruckig(1)
        self.inp = ruckig.InputParameter(1)
        self.inp.current_position = [0.0]
        self.inp.target_position = [length]
        self.traj = ruckig.Trajectory(1)

    def duration(self, lim: PathLimits) -> float:
        """Shortest time [s] under ``lim`` (infinite if ruckig refuses)."""
        self.inp.max_velocity = [lim.velocity]
        self.inp.max_acceleration = [lim.acceleration]
        self.inp.max_jerk = [lim.jerk]
        try:
            result = _calculate(self.otg, self.inp, self.traj)
        except TimingError:  # longer than ruckig allows: as good as impossible
            return math.inf
        if result not in _OK:
            return math.inf
        return float(self.traj.duration)


def path_limits(deriv: PathDerivatives, limits: Limits, length: float) -> PathLimits:
    """The (ṡ, s̈, s⃛) limits that keep every joint within ``limits`` and make the move fastest.

    The three joint constraints share one budget: a faster ṡ leaves less acceleration for s̈,
    and both leave less jerk for s⃛. A small grid over the split picks the shortest ruckig time.
    """
    budget = _PathBudget(deriv, limits)
    if not math.isfinite(budget.v_max):
        raise TimingError("the path does not move any joint: nothing to time")
    problem = _OneDof(length)
    best: PathLimits | None = None
    best_time = math.inf
    velocities = np.asarray(_SPLIT_VELOCITY) * budget.v_max
    a_max = budget.largest_accelerations(velocities)
    # every (ṡ, s̈) split at once, velocity-major as the search below takes them
    v_grid = np.repeat(velocities, len(_SPLIT_ACCELERATION))
    a_grid = (a_max[:, None] * np.asarray(_SPLIT_ACCELERATION)[None, :]).ravel()
    j_grid = budget.largest_jerks(v_grid, a_grid)
    for v, a, j in zip(v_grid.tolist(), a_grid.tolist(), j_grid.tolist(), strict=True):
        if a <= 0 or j <= 0:
            continue
        candidate = PathLimits(v, a, j)
        duration = problem.duration(candidate)
        if duration < best_time:
            best, best_time = candidate, duration
    if best is None:
        raise TimingError(
            "no path-parameter limits keep the joints within their limits: the path's curvature "
            f"needs more than the available acceleration/jerk (max |q''| = "
            f"{float(np.max(np.abs(deriv.d2))):.3g} rad/m², max |q'''| = "
            f"{float(np.max(np.abs(deriv.d3))):.3g} rad/m³)"
        )
    return best


def _one_dof_profile(length: float, lim: PathLimits) -> Any:
    traj, _ = _rest_to_rest(
        np.zeros(1), np.array([length]), Limits.of([lim.velocity], [lim.acceleration], [lim.jerk])
    )
    return traj


def _time_compression(
    traj: Any, path: Callable[[FloatArray, int], FloatArray], lim: PathLimits, limits: Limits
) -> float:
    """How much faster [×] the timed path ``traj`` may run and keep every joint within
    ``limits`` (≥ 1 where :func:`path_limits` was conservative).

    :func:`path_limits` budgets for the worst of q′, q″, q‴ along the path *and* the largest ṡ
    and s̈ at once; a real profile never has both. Here the joint velocity, acceleration and
    jerk of the timed path are evaluated on samples instead (q̇ = q′ṡ, q̈ = q′s̈ + q″ṡ²,
    q⃛ = q′s⃛ + 3q″ṡs̈ + q‴ṡ³, with |s⃛| at its limit). Running the same profile ``rate`` times
    faster scales them by rate, rate² and rate³, which is what scaling the s-limits the same
    way does to ruckig's time-optimal profile.
    """
    s, sd, sdd = _ruckig_evaluator(traj, 1)(np.linspace(0.0, float(traj.duration), _CHECK_SAMPLES))
    s = s[:, 0]
    d1, d2, d3 = path(s, 1), path(s, 2), path(s, 3)
    velocity = np.abs(d1 * sd)
    acceleration = np.abs(d1 * sdd + d2 * sd**2)
    jerk = np.abs(3.0 * d2 * sd * sdd + d3 * sd**3) + np.abs(d1) * lim.jerk
    used = (
        float(np.max(velocity / limits.velocity)),
        float(np.max(acceleration / limits.acceleration)),
        float(np.max(jerk / limits.jerk)),
    )
    rates = [(_COMPRESSION_MARGIN / u) ** (1.0 / k) for k, u in enumerate(used, 1) if u > 0.0]
    return max(1.0, min(rates, default=1.0))


def path_profile(
    path: Callable[[FloatArray, int], FloatArray],
    deriv: PathDerivatives,
    length: float,
    limits: Limits,
    dt: float = DEFAULT_DT,
) -> Trajectory:
    """Time a path q(s), s ∈ [0, ``length``] [m], by one ruckig profile of s.

    ``path(s, k)`` returns the k-th derivative of q at the path parameters ``s`` (n×dof);
    ``deriv`` holds dense samples of q', q'', q''' used to derive the s-limits.
    """
    if not length > 0:
        raise TimingError(f"path length must be positive, got {length}")
    lim = path_limits(deriv, limits, length)
    traj = _one_dof_profile(length, lim)
    rate = _time_compression(traj, path, lim, limits)
    if rate > 1.0:
        lim = PathLimits(lim.velocity * rate, lim.acceleration * rate**2, lim.jerk * rate**3)
        traj = _one_dof_profile(length, lim)

    profile = _ruckig_evaluator(traj, 1)

    def evaluate(times: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        s, sd, sdd = profile(times)  # n×1 each
        s = np.clip(s[:, 0], 0.0, length)
        q = path(s, 0)
        d1 = path(s, 1)
        d2 = path(s, 2)
        qd = d1 * sd
        qdd = d2 * sd**2 + d1 * sdd
        return q, qd, qdd

    return sample(evaluate, float(traj.duration), 1.0, dt)

"""Following one timed trajectory at the physics rate: setpoints, feedback, cancel and end checks.

:class:`TrajectoryExecution` is a small state machine driven by the simulation: every physics
step the world asks it for the step's setpoint, handing it a way to measure the joints. It knows
no PyBullet, so it can be tested alone.

- EXECUTING: setpoints from the :class:`TimedTrajectory`; the tracking error (desired − measured)
  is kept for feedback. An error above ``path_tolerance`` aborts with PATH_TOLERANCE_VIOLATED and
  holds the measured joints (the arm is blocked: stop pushing). The path check runs every few
  steps, noticing a violation within :data:`TRACKING_LATENCY` (5 ms) of simulated time.
- after the last point: the setpoint holds the final point; the goal is reached as soon as every
  joint is within ``goal_tolerance`` of it, else after ``goal_time`` it aborts with
  GOAL_TOLERANCE_VIOLATED naming the worst joint, and holds the measured joints. The default
  0.01 rad per joint accepts an arm held up by ≤ 1 mm of contact at the tool (a drop-off presses
  0.4 mm into the table) for every lever ≥ 0.1 m; measured: 0.4 mm costs ≤ 0.00025 rad, 1 mm
  ≤ 0.0006 rad, while a tool pushed 3 cm into the table misses by > 0.05 rad.
- CANCELING: a smooth stop from the desired state at cancel time (velocity ramps down along a
  smoothstep; peak deceleration within the acceleration limits, speeds never above the setpoint's),
  then CANCELED with error code 0 as ROS' joint_trajectory_controller reports it.

Methods are not thread-safe on their own: the world calls them under its lock.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from operator import sub
from typing import Any

import numpy as np
import ruckig

from schemas.codes import GoalStatus, TrajectoryError
from schemas.trajectory import FollowJointTrajectoryFeedback, FollowJointTrajectoryResult
from services.executor.timed_trajectory import FloatArray, TimedTrajectory


@dataclass(frozen=True)
class Tolerances:
    """Path and goal tolerances [rad] and the settling time allowed after the last point [s]."""

    path_tolerance: float = 0.2
    goal_tolerance: float = 0.01
    goal_time: float = 1.0


class StopProfile:
    """A time-synchronised, jerk-limited stop from positions ``q0`` [rad] and velocities ``v0``
    [rad/s] (ruckig's velocity interface, target velocity 0), within ``a_max`` [rad/s²] and
    ``j_max`` [rad/s³] on every joint: as short as the limits allow.
    """

    def __init__(
        self, q0: FloatArray, v0: FloatArray, a_max: FloatArray, j_max: FloatArray
    ) -> None:
        self.q0 = q0.copy()
        self.v0 = v0.copy()
        dof = len(v0)
        self._trajectory: Any = None
        self.duration = 0.0
        if dof == 0 or not np.any(np.abs(v0) > 1e-9):
            return
        inp = ruckig.InputParameter(dof)
        inp.control_interface = ruckig.ControlInterface.Velocity
        inp.synchronization = ruckig.Synchronization.Time
        inp.current_position = q0.tolist()
        inp.current_velocity = v0.tolist()
        inp.current_acceleration = [0.0] * dof
        inp.target_velocity = [0.0] * dof
        inp.target_acceleration = [0.0] * dof
        inp.max_velocity = (np.abs(v0) + 1.0).tolist()
        inp.max_acceleration = a_max.tolist()
        inp.max_jerk = j_max.tolist()
        trajectory = ruckig.Trajectory(dof)
        result = ruckig.Ruckig(dof).calculate(inp, trajectory)
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise RuntimeError(f"ruckig could not plan the stop: {result}")
        self._trajectory = trajectory
        self.duration = float(trajectory.duration)

    def sample(self, t: float) -> tuple[FloatArray, FloatArray]:
        """Positions [rad] and velocities [rad/s] at ``t`` [s] after the stop began."""
        if self._trajectory is None:
            return self.q0.copy(), np.zeros_like(self.v0)
        q, v, _ = self._trajectory.at_time(min(max(t, 0.0), self.duration))
        if t >= self.duration:
            return np.asarray(q, dtype=float), np.zeros_like(self.v0)
        return np.asarray(q, dtype=float), np.asarray(v, dtype=float)


#: Longest time [s, simulated] by which the path-tolerance check may notice a violation after
#: the state that shows it: the check runs every 1 + floor(TRACKING_LATENCY / dt) steps (every
#: other step at 240 Hz: 4.2 ms late at most; each check reads the joints, ~10 % of a UR10
#: step). The goal check after the last point runs every step (it decides when the goal is
#: reached).
TRACKING_LATENCY = 0.005

#: Grid rows turned into plain lists at a time (a second at 240 Hz).
ROWS = 240

#: Longest stretch of a trajectory sampled on the step grid at its start [s] (at 240 Hz, 30 s
#: are 7,200 steps, ≈ 0.8 MB for 7 joints); later steps sample as they go.
GRID_SPAN = 30.0


class TrajectoryExecution:
    """One trajectory being followed; created by the world, polled by the service."""

    def __init__(
        self,
        trajectory: TimedTrajectory,
        accel_limits: FloatArray,
        tolerances: Tolerances,
        dt: float,
        started_at: float,
        jerk_limits: FloatArray | None = None,
    ) -> None:
        self.trajectory = trajectory
        self.tolerances = tolerances
        self.started_at = started_at
        self._accel = accel_limits[trajectory.indices]
        self._jerk = (
            jerk_limits[trajectory.indices] if jerk_limits is not None else 10.0 * self._accel
        )
        self._dt = dt
        self._elapsed = 0.0
        #: The setpoint of every step, sampled at once (a step then only looks it up), handed
        #: out as plain lists :data:`ROWS` rows at a time (:meth:`_grid_row`).
        self._grid_q, self._grid_v = trajectory.sample_grid(dt, GRID_SPAN)
        self._rows_from = 0
        self._rows_q: list[list[float]] = []
        self._rows_v: list[list[float]] = []
        self._rows_end = 0  # (the step after the rows at hand)
        #: Whether the trajectory drives every arm joint in arm order (the usual case: its
        #: setpoints are then the arm's commands as they are).
        self._index_list = trajectory.indices.tolist()
        self.all_joints = self._index_list == list(range(len(accel_limits)))
        self._duration = trajectory.duration
        self._grid_len = len(self._grid_q)
        self._path_tolerance = tolerances.path_tolerance
        #: Every how many steps the path tolerance is checked (:data:`TRACKING_LATENCY`).
        self._check_every = 1 + int(TRACKING_LATENCY / dt + 1e-9)
        self._step = 0
        self._status = GoalStatus.EXECUTING
        #: The setpoint handed out last (the first step's until then).
        self._setpoint: tuple[list[float], list[float]] = (
            self._grid_q[0].tolist(),
            self._grid_v[0].tolist(),
        )
        self._error: list[float] = [0.0] * len(trajectory.indices)
        #: The progress once it no longer follows the clock (cancel, abort, success; None
        #: before: :meth:`feedback` computes it from the time, no step writes it).
        self._progress: float | None = None
        #: Steps below this take :meth:`advance`'s short path (executing on the grid); 0 once
        #: canceling or done.
        self._fast_steps = self._grid_len
        self._stop: StopProfile | None = None
        self._stop_elapsed = 0.0
        self._cancel_requested = False
        self._result: FollowJointTrajectoryResult | None = None
        self._finished = False  # (read every step: a plain flag, the event for waiters)
        self._done = threading.Event()

    # --- read side (service threads; values are replaced, never mutated in place) ---
    @property
    def joint_names(self) -> tuple[str, ...]:
        """The trajectory's joints, in the order of its feedback errors."""
        return self.trajectory.names

    @property
    def status(self) -> GoalStatus:
        """EXECUTING, CANCELING, SUCCEEDED, CANCELED or ABORTED."""
        return self._status

    @property
    def done(self) -> bool:
        """True once the execution has ended (result available)."""
        return self._finished

    @property
    def result(self) -> FollowJointTrajectoryResult | None:
        """The result (control_msgs error code and message) once done, else None."""
        return self._result

    def feedback(self) -> FollowJointTrajectoryFeedback:
        """Progress (0–1), time since start [s] and tracking error per joint [rad]."""
        return FollowJointTrajectoryFeedback(
            progress=self._progress_now(),
            time=self._elapsed,
            error=[float(e) for e in self._error],
        )

    def _progress_now(self) -> float:
        """The fraction of the trajectory's time elapsed (0–1), or where it stopped."""
        if self._progress is not None:
            return self._progress
        return min(self._elapsed / self._duration, 1.0) if self._duration > 0 else 1.0

    def wait(self, timeout: float | None = None) -> bool:
        """Block until done or ``timeout`` [s, wall clock]; True when done."""
        return self._done.wait(timeout)

    # --- write side (the simulation thread, under the world's lock) ---
    def request_cancel(self) -> None:
        """Begin a smooth stop at the next step (no effect once done)."""
        if not self.done:
            self._cancel_requested = True
            self._fast_steps = 0

    def abort(
        self,
        message: str,
        hold: FloatArray | Sequence[float],
        code: int = TrajectoryError.PATH_TOLERANCE_VIOLATED,
    ) -> None:
        """End now with ABORTED and ``code``; the arm holds ``hold`` [rad]."""
        held = [float(q) for q in hold]
        self._setpoint = (held, [0.0] * len(held))
        self._finish(GoalStatus.ABORTED, code, message)

    def advance(self, measure: Callable[[], Sequence[float]]) -> tuple[list[float], list[float]]:
        """The setpoint (positions [rad], velocities [rad/s]) of the trajectory joints for the
        coming step; ``measure()`` gives the measured arm joints [rad] now (all of them, in arm
        order), asked only on the steps that check the tracking (:data:`TRACKING_LATENCY`).

        The setpoint is the desired state *now*: PyBullet's position motor ends a step at
        target + target velocity · dt, i.e. on the desired state of the step's end. This runs
        every physics step: plain floats, no numpy for a handful of joints (the same IEEE
        arithmetic, a fifth of the time).
        """
        step = self._step
        if step < self._fast_steps and self._elapsed <= self._duration:
            # The short path (almost every step): executing, the setpoint on the grid.
            desired = (
                (self._rows_q[step - self._rows_from], self._rows_v[step - self._rows_from])
                if step < self._rows_end
                else self._grid_row(step)
            )
            if step % self._check_every == 0:
                q = measure() if self.all_joints else self._measured(measure)
                self._error = error = list(map(sub, desired[0], q))
                if max(map(abs, error)) > self._path_tolerance:
                    self.abort(self._joint_message("path tolerance violated", _worst(error)), q)
                    return self._setpoint
            self._setpoint = desired
            self._elapsed += self._dt
            self._step = step + 1
            return desired
        return self._advance_slow(measure)

    def _advance_slow(
        self, measure: Callable[[], Sequence[float]]
    ) -> tuple[list[float], list[float]]:
        """:meth:`advance` off the short path: done, canceling, past the grid or the last
        point."""
        if self._finished:
            return self._setpoint
        if self._cancel_requested:
            if self._stop is None:
                self._progress = self._progress_now()
                self._status = GoalStatus.CANCELING
                now_q, now_v = self.trajectory.sample(self._elapsed)
                self._stop = StopProfile(now_q, now_v, self._accel, self._jerk)
            return self._advance_stop(self._measured(measure))
        step = self._step
        if step < self._grid_len:
            desired = self._grid_row(step)
        else:  # past the grid: a long trajectory's later part, or after the end
            dq, dv = self.trajectory.sample(self._elapsed)
            desired = (dq.tolist(), dv.tolist())
        elapsed = self._elapsed
        if elapsed <= self._duration:
            if step % self._check_every == 0:
                q = self._measured(measure)
                self._error = error = list(map(sub, desired[0], q))
                if max(map(abs, error)) > self._path_tolerance:
                    self.abort(self._joint_message("path tolerance violated", _worst(error)), q)
                    return self._setpoint
        else:  # after the last point: the goal check, every step
            q = self._measured(measure)
            self._error = error = list(map(sub, desired[0], q))
            largest = max(map(abs, error))
            if largest <= self.tolerances.goal_tolerance:
                self._setpoint = desired
                self._finish(
                    GoalStatus.SUCCEEDED,
                    TrajectoryError.SUCCESSFUL,
                    f"reached the goal in {elapsed:.3f} s (largest error "
                    f"{largest:.2g} rad on {self.trajectory.names[_worst(error)]!r})",
                )
                return self._setpoint
            if elapsed - self._duration > self.tolerances.goal_time:
                message = self._joint_message(
                    "goal tolerance violated",
                    _worst(error),
                    self.tolerances.goal_tolerance,
                    f" {self.tolerances.goal_time} s after the last point",
                )
                self.abort(message, q, TrajectoryError.GOAL_TOLERANCE_VIOLATED)
                return self._setpoint
        self._setpoint = desired
        self._elapsed = elapsed + self._dt
        self._step = step + 1
        return self._setpoint

    def _grid_row(self, step: int) -> tuple[list[float], list[float]]:
        """The setpoint of ``step`` (< the grid's length) from the grid's rows as plain lists,
        turning the next :data:`ROWS` rows into lists when ``step`` is past those at hand."""
        row = step - self._rows_from
        if row >= len(self._rows_q):
            self._rows_from, row = step, 0
            self._rows_q = self._grid_q[step : step + ROWS].tolist()
            self._rows_v = self._grid_v[step : step + ROWS].tolist()
            self._rows_end = step + len(self._rows_q)
        return self._rows_q[row], self._rows_v[row]

    def _measured(self, measure: Callable[[], Sequence[float]]) -> Sequence[float]:
        """The trajectory joints' measured positions [rad] now."""
        measured = measure()
        return measured if self.all_joints else [measured[i] for i in self._index_list]

    def _advance_stop(self, q: Sequence[float]) -> tuple[list[float], list[float]]:
        assert self._stop is not None
        dq, dv = self._stop.sample(self._stop_elapsed)
        self._error = (dq - np.asarray(q, dtype=float)).tolist()
        self._setpoint = (dq.tolist(), dv.tolist())
        if self._stop_elapsed >= self._stop.duration:
            self._finish(
                GoalStatus.CANCELED,
                TrajectoryError.SUCCESSFUL,
                f"canceled at {self._elapsed:.3f} s; stopped in {self._stop.duration:.3f} s",
            )
            return self._setpoint
        self._stop_elapsed += self._dt
        self._elapsed += self._dt
        return self._setpoint

    def _joint_message(
        self, what: str, worst: int, tolerance: float | None = None, when: str = ""
    ) -> str:
        tol = self.tolerances.path_tolerance if tolerance is None else tolerance
        return (
            f"{what}{when}: joint {self.trajectory.names[worst]!r} is "
            f"{abs(self._error[worst]):.4g} rad from its setpoint (tolerance {tol} rad) at "
            f"t = {self._elapsed:.3f} s"
        )

    def _finish(self, status: GoalStatus, code: int, message: str) -> None:
        self._progress = 1.0 if status == GoalStatus.SUCCEEDED else self._progress_now()
        self._fast_steps = 0
        self._status = status
        self._result = FollowJointTrajectoryResult(error_code=code, message=message)
        self._finished = True
        self._done.set()


def _worst(error: Sequence[float]) -> int:
    """The index of the largest error by magnitude (the first of equals, as ``np.argmax``)."""
    magnitudes = [abs(e) for e in error]
    return magnitudes.index(max(magnitudes))

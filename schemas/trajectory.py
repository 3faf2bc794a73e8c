"""Joint trajectories, joint states and the simulated clock."""

from __future__ import annotations

import msgspec

from schemas.geometry import Finite


class TrajectoryPoint(msgspec.Struct, forbid_unknown_fields=True):
    """One timed point: positions [rad or m], velocities, accelerations, time_from_start [s]."""

    positions: list[Finite]
    time_from_start: Finite
    velocities: list[Finite] = []
    accelerations: list[Finite] = []


class JointTrajectory(msgspec.Struct, forbid_unknown_fields=True):
    """A timed joint trajectory."""

    joint_names: list[str]
    points: list[TrajectoryPoint]


class FollowJointTrajectoryGoal(msgspec.Struct, forbid_unknown_fields=True):
    """Goal of the executor's ``follow_joint_trajectory`` action."""

    trajectory: JointTrajectory


class FollowJointTrajectoryResult(msgspec.Struct):
    """Result with control_msgs' ``error_code`` (see :class:`schemas.codes.TrajectoryError`);
    ``stamp``: the simulated time [s] of the state at the end, published on joint_states
    before this result was sent (a joint_states message stamped at or after it shows the
    arm where the trajectory left it; 0: not executed)."""

    error_code: int
    message: str = ""
    stamp: float = 0.0


class FollowJointTrajectoryFeedback(msgspec.Struct):
    """Progress (0–1), simulated time since start [s], tracking error per joint [rad]."""

    progress: float
    time: float
    error: list[float] = []


class JointState(msgspec.Struct):
    """``joint_states`` publication: stamp [s, simulated], positions [rad], velocities [rad/s]."""

    stamp: float
    name: list[str]
    position: list[float]
    velocity: list[float]


class Clock(msgspec.Struct):
    """``clock`` publication: simulated time [s]."""

    time: float

"""The motion-planning exceptions: one root, :class:`MotionError`, with specific subclasses."""

from __future__ import annotations


class MotionError(Exception):
    """Root of every planning failure of cart_move."""


class UnreachableError(MotionError):
    """No joint configuration puts the tool at the requested pose (within joint limits)."""

    def __init__(self, message: str, best_q: object = None) -> None:
        super().__init__(message)
        #: The closest configuration found (joints [rad]), when there is one.
        self.best_q = best_q


class PathNotValidError(MotionError):
    """A path cannot be followed: a Cartesian waypoint failed, or the joints would jump."""

    def __init__(self, message: str, waypoint: int | None = None) -> None:
        super().__init__(message)
        #: Index of the failing Cartesian waypoint (0 = start), when there is one.
        self.waypoint = waypoint


class JointLimitError(MotionError):
    """A joint configuration or a goal lies outside the joint limits."""


class CollisionError(MotionError):
    """A planned path collides with the world or with the robot itself."""

    def __init__(self, message: str, sample: int | None = None, pair: tuple[str, str] = ("", "")):
        super().__init__(message)
        #: Index of the colliding sample found in the checked path (checked coarse to fine:
        #: not necessarily the first along it).
        self.sample = sample
        #: The two bodies in contact (link or obstacle names).
        self.pair = pair


class TimingError(MotionError):
    """The time parametrisation failed (ruckig refused the limits or the states)."""


class NoPathError(CollisionError):
    """No collision-free joint path can exist: the start or every goal configuration collides."""


class PlanningTimeoutError(MotionError):
    """The search for a path around obstacles found none within its time budget."""

    def __init__(self, message: str, budget: float) -> None:
        super().__init__(message)
        #: The budget that ran out [s].
        self.budget = budget

"""The coordinator's failures, each with its own return code (never a lower layer's)."""

from __future__ import annotations

from schemas.codes import ManipReturn
from schemas.geometry import PoseStamped


class CoordinatorError(Exception):
    """Root of the coordinator's errors."""


class ManipFailure(CoordinatorError):
    """A task failed with ``code`` (:class:`schemas.codes.ManipReturn`) and a reason; the
    codes of the layer that failed and the last pose seen travel with it."""

    def __init__(
        self,
        code: ManipReturn,
        message: str,
        *,
        grabber_code: int = -1,
        finder_code: int = -1,
        object_pose: PoseStamped | None = None,
    ) -> None:
        self.code = code
        self.message = message
        self.grabber_code = grabber_code
        self.finder_code = finder_code
        self.object_pose = object_pose
        super().__init__(f"{code.name}: {message}")


class TaskCancelled(ManipFailure):
    """The goal was cancelled; the message says what the object grabber left behind."""

    def __init__(self, message: str, grabber_code: int = -1) -> None:
        super().__init__(ManipReturn.ABORTED, message, grabber_code=grabber_code)


class Misplaced(ManipFailure):
    """The object was dropped off but seen outside the tolerances; ``report`` says by how much."""

    def __init__(self, message: str, report: str) -> None:
        super().__init__(ManipReturn.FAILED_DROPOFF, message)
        self.report = report

"""The object grabber's failures, each carrying its own return code (never a lower layer's)."""

from __future__ import annotations

from schemas.codes import GrabberReturn


class GrabberFailure(Exception):
    """A task failed with ``code`` (:class:`schemas.codes.GrabberReturn`) and a reason."""

    def __init__(self, code: GrabberReturn, message: str) -> None:
        self.code = code
        self.message = message
        super().__init__(f"{code.name}: {message}")


class Cancelled(GrabberFailure):
    """The goal was cancelled; the message says what the gripper holds."""

    def __init__(self, message: str) -> None:
        super().__init__(GrabberReturn.OBJECT_GRABBER_CANCELLED, message)

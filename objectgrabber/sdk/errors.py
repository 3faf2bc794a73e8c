"""SDK errors: a failed task or motion, with the server's code, name and message."""

from __future__ import annotations

from objectgrabber.bus.errors import BusError
from schemas.codes import CartReturn, GoalStatus, GrabberReturn


class TaskFailed(BusError):
    """An object_grabber goal ended without SUCCESS."""

    def __init__(self, code: int, message: str, status: GoalStatus) -> None:
        self.code = code
        self.message = message
        self.status = status
        try:
            self.name = GrabberReturn(code).name
        except ValueError:
            self.name = f"code {code}"
        super().__init__(f"{self.name} ({status.name}): {message}")


class MotionFailed(BusError):
    """A cart_move command ended without SUCCESS."""

    def __init__(self, code: int, message: str) -> None:
        self.code = code
        self.message = message
        try:
            self.name = CartReturn(code).name
        except ValueError:
            self.name = f"code {code}"
        super().__init__(f"{self.name}: {message}")

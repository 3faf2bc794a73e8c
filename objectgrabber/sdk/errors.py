"""SDK errors: a failed task or motion, with the server's code, name and message."""

from __future__ import annotations

from objectgrabber.bus.errors import BusError
from schemas.codes import CartReturn, GoalStatus, GrabberReturn, ManipReturn
from schemas.coordinator import CoordinatorResult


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


class ManipFailed(BusError):
    """A coordinator goal ended without MANIP_SUCCESS; ``result`` is its full result."""

    def __init__(self, result: CoordinatorResult, status: GoalStatus) -> None:
        self.result = result
        self.code = result.manip_return_code
        self.message = result.message
        self.status = status
        try:
            self.name = ManipReturn(self.code).name
        except ValueError:
            self.name = f"code {self.code}"
        super().__init__(f"{self.name} ({status.name}): {self.message}")

"""The coordinator's view of the cell: object_finder and object_grabber of one fleet.

Bus failures become :class:`ManipFailure` with the coordinator's own code; a cancel of the
coordinator's goal cancels the object grabber's goal and waits (bounded) for it to end.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from objectgrabber.bus.action import ActionClient, ClientGoal, GoalOutcome
from objectgrabber.bus.errors import BusError, GoalInterrupted, GoalRejectedError, ServiceError
from objectgrabber.bus.service import ServiceClient
from schemas import keys
from schemas.codes import GoalStatus, GrabberReturn, ManipReturn
from schemas.object_finder import FindReply, FindRequest
from schemas.object_grabber import ObjectGrabberFeedback, ObjectGrabberGoal, ObjectGrabberResult
from services.coordinator.errors import ManipFailure, TaskCancelled

log = logging.getLogger(__name__)

#: Longest wait for the object grabber to end its goal after a cancel [s, wall clock].
CANCEL_WAIT = 10.0
#: Longest wait for one object grabber goal [s, wall clock].
TASK_TIMEOUT = 600.0
#: The object grabber's feedback stages before anything moves.
PLANNING_STAGES = frozenset({"plan", "verify"})
#: Longest wait for object_finder's answer [s] (a render and a fit take ≈ 0.1–0.3 s).
FINDER_TIMEOUT = 10.0


@dataclass(frozen=True)
class GrabberOutcome:
    """An object grabber goal that ended: its result and whether it got past planning."""

    result: ObjectGrabberResult
    past_planning: bool

    @property
    def ok(self) -> bool:
        """Whether the goal ended SUCCESS."""
        return self.result.return_code == GrabberReturn.SUCCESS


class CellLayers:
    """Typed, translated calls to object_finder and object_grabber of one fleet."""

    def __init__(self, session: zenoh.Session, fleet: str) -> None:
        self._finder = ServiceClient[FindReply](
            session,
            keys.service_key(fleet, keys.OBJECT_FINDER),
            FindReply,
            timeout=FINDER_TIMEOUT,
        )
        self._grabber: ActionClient[ObjectGrabberGoal, ObjectGrabberResult] = ActionClient(
            session,
            keys.service_key(fleet, keys.OBJECT_GRABBER),
            ObjectGrabberResult,
            ObjectGrabberFeedback,
        )

    def find(self, object_id: int, surface_ht: float | None = None) -> FindReply:
        """Ask object_finder for ``object_id``; an error or no answer is FAILED_PERCEPTION."""
        try:
            return self._finder.call(FindRequest(object_id, surface_ht))
        except ServiceError as exc:
            raise ManipFailure(
                ManipReturn.FAILED_PERCEPTION, f"object_finder: {exc.code}: {exc.message}"
            ) from exc
        except BusError as exc:
            raise ManipFailure(ManipReturn.FAILED_PERCEPTION, f"object_finder: {exc}") from exc

    def grabber(
        self,
        goal: ObjectGrabberGoal,
        cancel: threading.Event,
        feedback: Callable[[ObjectGrabberFeedback], None],
        failure: ManipReturn,
    ) -> GrabberOutcome:
        """Run an object grabber goal to its end; ``failure`` is the code of a goal that could
        not be sent or whose server went away. On ``cancel`` the goal is cancelled and
        :class:`TaskCancelled` raised once it ended."""
        past_planning = [False]

        def on_feedback(fb: ObjectGrabberFeedback) -> None:
            if fb.stage not in PLANNING_STAGES:
                past_planning[0] = True
            feedback(fb)

        try:
            handle = self._grabber.send_goal(goal, on_feedback)
        except GoalRejectedError as exc:
            raise ManipFailure(
                failure,
                f"object_grabber refused the goal: {exc.reason}",
                grabber_code=int(GrabberReturn.OBJECT_GRABBER_BUSY),
            ) from exc
        except BusError as exc:
            raise ManipFailure(failure, f"object_grabber: {exc}") from exc
        try:
            outcome: GoalOutcome[ObjectGrabberResult] = handle.result(TASK_TIMEOUT, cancel)
        except GoalInterrupted:
            raise self._cancelled(handle) from None
        except BusError as exc:
            raise ManipFailure(failure, f"object_grabber: {exc}") from exc
        if outcome.status == GoalStatus.CANCELED:
            raise TaskCancelled(
                f"the object grabber's goal was cancelled: {outcome.result.message}",
                outcome.result.return_code,
            )
        return GrabberOutcome(outcome.result, past_planning[0])

    def _cancelled(self, handle: ClientGoal[ObjectGrabberResult]) -> TaskCancelled:
        """Cancel a running object grabber goal and wait (bounded) until it ended."""
        try:
            handle.cancel()
            outcome = handle.result(timeout=CANCEL_WAIT)
        except BusError as exc:
            log.warning("cancelling the object grabber's goal: %s", exc)
            return TaskCancelled(f"cancelled; the object grabber may still be working ({exc})")
        return TaskCancelled(
            f"cancelled; object grabber: {outcome.result.message}", outcome.result.return_code
        )

"""The object grabber's view of the layers below it: manip_query, gripper and cart_move.

Every lower-layer failure is translated into a :class:`GrabberFailure` with the grabber's own
return code; nothing is passed through.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from typing import Any

import zenoh

from objectgrabber.bus.action import ActionClient, GoalOutcome
from objectgrabber.bus.errors import BusError, GoalInterrupted, GoalRejectedError, ServiceError
from objectgrabber.bus.service import PendingReply, ServiceClient
from schemas import keys
from schemas.cart_move import CartMoveFeedback, CartMoveGoal, CartMoveResult
from schemas.codes import CartCommand, CartReturn, ErrorCode, GoalStatus, GrabberReturn
from schemas.gripper import GripperReply, GripperRequest
from schemas.manip_query import ManipQueryReply, ManipQueryRequest
from services.object_grabber.errors import Cancelled, GrabberFailure

log = logging.getLogger(__name__)

#: Longest wait for cart_move to stop after a cancel [s, wall clock].
CANCEL_WAIT = 5.0
#: Longest wait for cart_move to accept a motion [s, wall clock]; a motion request that
#: reaches it later (it was frozen) is refused by cart_move, so nothing moves behind our back.
#: Shorter than the fleet's lease (3 s), after which a frozen cart_move is reported gone.
EXECUTE_ACCEPT = 2.0


class Layers:
    """Typed, translated calls to manip_query, gripper and cart_move of one fleet."""

    def __init__(self, session: zenoh.Session, fleet: str, gripper_id: int) -> None:
        self.gripper_id = gripper_id
        self._manip = ServiceClient[ManipQueryReply](
            session, keys.service_key(fleet, keys.MANIP_QUERY), ManipQueryReply, timeout=5.0
        )
        self._gripper = ServiceClient[GripperReply](
            session, keys.service_key(fleet, keys.GRIPPER), GripperReply, timeout=10.0
        )
        self._cart: ActionClient[CartMoveGoal, CartMoveResult] = ActionClient(
            session, keys.service_key(fleet, keys.CART_MOVE), CartMoveResult, CartMoveFeedback
        )

    # ---- manip_query ---------------------------------------------------------------------
    def manip_all(
        self, object_id: int, query_codes: Sequence[int], grasp_option: int = 0
    ) -> list[ManipQueryReply]:
        """Several manip_query questions about ``object_id``, asked at once (one round trip)."""
        return self.manip_soon(object_id, query_codes, grasp_option)()

    def manip_soon(
        self, object_id: int, query_codes: Sequence[int], grasp_option: int = 0
    ) -> Callable[[], list[ManipQueryReply]]:
        """Ask :meth:`manip_all` now; the returned function waits for the replies (errors as
        :meth:`manip_all`, raised then). A reply never waited for is dropped."""
        pending = [
            self._manip.request(ManipQueryRequest(object_id, self.gripper_id, code, grasp_option))
            for code in query_codes
        ]
        return lambda: self._manip_replies(pending)

    def _manip_replies(
        self, pending: Sequence[PendingReply[ManipQueryReply]]
    ) -> list[ManipQueryReply]:
        try:
            return [reply.result() for reply in pending]
        except ServiceError as exc:
            if exc.code == ErrorCode.UNKNOWN_OBJECT:
                raise GrabberFailure(GrabberReturn.FAILED_OBJECT_UNKNOWN, exc.message) from exc
            if exc.code == ErrorCode.UNKNOWN_GRIPPER:
                raise GrabberFailure(
                    GrabberReturn.NO_KNOWN_GRASP_OPTIONS_THIS_GRIPPER_AND_OBJECT, exc.message
                ) from exc
            raise GrabberFailure(
                GrabberReturn.NO_KNOWN_GRASP_OPTIONS_THIS_GRIPPER_AND_OBJECT,
                f"manip_query: {exc.code}: {exc.message}",
            ) from exc
        except BusError as exc:
            raise GrabberFailure(
                GrabberReturn.LOWER_LAYER_UNAVAILABLE, f"manip_query: {exc}"
            ) from exc

    # ---- gripper -------------------------------------------------------------------------
    def gripper(self, cmd_code: int) -> GripperReply:
        """Run a generic gripper command; service errors are GRIPPER_FAILURE."""
        return self.gripper_soon(cmd_code)()

    def gripper_soon(self, cmd_code: int) -> Callable[[], GripperReply]:
        """Send a generic gripper command now; the returned function waits for its reply
        (other questions asked meanwhile share the round trip). Errors as :meth:`gripper`."""
        pending = self._gripper.request(GripperRequest(cmd_code))

        def reply() -> GripperReply:
            try:
                return pending.result()
            except ServiceError as exc:
                raise GrabberFailure(
                    GrabberReturn.GRIPPER_FAILURE, f"gripper: {exc.code}: {exc.message}"
                ) from exc
            except BusError as exc:
                raise GrabberFailure(GrabberReturn.GRIPPER_FAILURE, f"gripper: {exc}") from exc

        return reply

    # ---- cart_move -----------------------------------------------------------------------
    def cart(self, goal: CartMoveGoal) -> CartMoveResult:
        """Run a non-executing cart_move command (planning, queries) and return its result."""
        try:
            outcome = self._cart.run(goal, timeout=30.0)
        except BusError as exc:
            raise GrabberFailure(
                GrabberReturn.LOWER_LAYER_UNAVAILABLE, f"cart_move: {exc}"
            ) from exc
        return outcome.result

    def execute(
        self,
        plan_id: str,
        cancel: threading.Event,
        on_feedback: Callable[[CartMoveFeedback], None] | None = None,
    ) -> CartMoveResult:
        """Execute a plan; on ``cancel`` stop the arm (bounded) and raise :class:`Cancelled`."""
        goal = CartMoveGoal(CartCommand.EXECUTE_PLANNED_PATH, plan_id=plan_id)
        try:
            handle = self._cart.send_goal(goal, on_feedback, timeout=EXECUTE_ACCEPT)
        except GoalRejectedError as exc:
            raise GrabberFailure(
                GrabberReturn.FAILED_CANNOT_REACH, f"cart_move refused to execute: {exc.reason}"
            ) from exc
        except BusError as exc:
            raise GrabberFailure(
                GrabberReturn.LOWER_LAYER_UNAVAILABLE, f"cart_move: {exc}"
            ) from exc
        try:
            outcome: GoalOutcome[CartMoveResult] = handle.result(timeout=600.0, interrupt=cancel)
        except GoalInterrupted:
            raise Cancelled(f"cancelled while the arm moved; {self._stop(handle)}") from None
        except BusError as exc:
            raise GrabberFailure(
                GrabberReturn.LOWER_LAYER_UNAVAILABLE, f"cart_move: {exc}"
            ) from exc
        if outcome.status == GoalStatus.CANCELED:
            raise Cancelled("cart_move goal was cancelled")
        return outcome.result

    def _stop(self, handle: Any) -> str:
        """Cancel a running cart_move goal and wait (bounded) until the arm stopped."""
        try:
            handle.cancel()
            outcome = handle.result(timeout=CANCEL_WAIT)
        except BusError as exc:
            log.warning("stopping cart_move after a cancel: %s", exc)
            return f"the arm may still be moving ({exc})"
        return str(outcome.result.message)

    def cart_ok(self, result: CartMoveResult) -> bool:
        """Whether a cart_move result is SUCCESS."""
        return result.return_code == CartReturn.SUCCESS

"""``ObjectGrabber``: the task-level SDK (grab, drop off, waiting pose) of one fleet.

>>> from objectgrabber.sdk import ObjectGrabber, connect, object_pose
>>> with connect() as session:
...     grabber = ObjectGrabber(session, "ur10")
...     grabber.move_to_waiting_pose()
...     grabber.grab(1000, object_pose(0.5, -0.35, 0.7921, yaw=2.0011))
...     grabber.dropoff(1000, object_pose(0.5, -0.35, 0.7921, yaw=3.1416))
"""

from __future__ import annotations

from collections.abc import Callable

import zenoh

from objectgrabber.bus.action import ActionClient, ClientGoal, GoalOutcome
from objectgrabber.sdk.errors import TaskFailed
from schemas import keys
from schemas.codes import ActionCode, GoalStatus
from schemas.geometry import Pose, PoseStamped
from schemas.object_grabber import ObjectGrabberFeedback, ObjectGrabberGoal, ObjectGrabberResult

FeedbackCallback = Callable[[ObjectGrabberFeedback], None]


class ObjectGrabber:
    """Client of ``grabber/<fleet>/object_grabber``; methods block until the task ends.

    Failures raise :class:`TaskFailed` carrying the grabber's return code; ``feedback`` receives
    each stage and progress (0–1); :meth:`cancel` stops the running goal.
    """

    def __init__(
        self,
        session: zenoh.Session,
        fleet: str,
        feedback: FeedbackCallback | None = None,
        timeout: float = 600.0,
    ) -> None:
        self.fleet = fleet
        self.feedback = feedback
        self.timeout = timeout
        self._client: ActionClient[ObjectGrabberGoal, ObjectGrabberResult] = ActionClient(
            session,
            keys.service_key(fleet, keys.OBJECT_GRABBER),
            ObjectGrabberResult,
            ObjectGrabberFeedback,
        )
        self._current: ClientGoal[ObjectGrabberResult] | None = None

    def send(self, goal: ObjectGrabberGoal) -> ObjectGrabberResult:
        """Send any goal and wait; raise :class:`TaskFailed` unless it SUCCEEDED."""
        self._current = self._client.send_goal(goal, self.feedback)
        try:
            outcome: GoalOutcome[ObjectGrabberResult] = self._current.result(self.timeout)
        finally:
            self._current = None
        if outcome.status != GoalStatus.SUCCEEDED:
            raise TaskFailed(outcome.result.return_code, outcome.result.message, outcome.status)
        return outcome.result

    def grab(
        self,
        object_id: int,
        pose: PoseStamped | Pose,
        grasp_option: int = 0,
        speed_factor: float = 1.0,
    ) -> ObjectGrabberResult:
        """Pick up ``object_id`` lying at ``pose`` (a bare Pose is in ``system_ref_frame``)."""
        return self.send(
            ObjectGrabberGoal(
                ActionCode.GRAB_OBJECT, object_id, _stamped(pose), grasp_option, speed_factor
            )
        )

    def dropoff(
        self,
        object_id: int,
        pose: PoseStamped | Pose,
        grasp_option: int = 0,
        speed_factor: float = 1.0,
    ) -> ObjectGrabberResult:
        """Put the held object down so that it ends at ``pose``."""
        return self.send(
            ObjectGrabberGoal(
                ActionCode.DROPOFF_OBJECT,
                object_id,
                _stamped(pose),
                grasp_option,
                speed_factor,
            )
        )

    def move_to_waiting_pose(self, speed_factor: float = 1.0) -> ObjectGrabberResult:
        """Move the arm to its waiting pose."""
        return self.send(
            ObjectGrabberGoal(ActionCode.MOVE_TO_WAITING_POSE, speed_factor=speed_factor)
        )

    def set_speed_factor(self, speed_factor: float) -> ObjectGrabberResult:
        """Scale every later motion (velocity × f, acceleration × f², jerk × f³)."""
        return self.send(ObjectGrabberGoal(ActionCode.SET_SPEED_FACTOR, speed_factor=speed_factor))

    def test(self) -> ObjectGrabberResult:
        """TEST_CODE: is the object grabber there and ready?"""
        return self.send(ObjectGrabberGoal(ActionCode.TEST_CODE))

    def cancel(self) -> None:
        """Cancel the running goal (from another thread)."""
        if self._current is not None:
            self._current.cancel()
        else:
            self._client.cancel("")


def _stamped(pose: PoseStamped | Pose) -> PoseStamped:
    return pose if isinstance(pose, PoseStamped) else PoseStamped(pose)

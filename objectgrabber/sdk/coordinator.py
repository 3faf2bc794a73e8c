"""``Coordinator``: move objects by their ID alone — the cell finds them.

>>> from objectgrabber.sdk import Coordinator, connect, object_pose
>>> with connect() as session:
...     cell = Coordinator(session, "ur10")
...     print(cell.find(1000))                                    # where the block is
...     cell.move(1000, object_pose(0.6, -0.2, 0.7921, yaw=0.0))  # find, grab, drop off, look
"""

from __future__ import annotations

from collections.abc import Callable

import zenoh

from objectgrabber.bus.action import ActionClient, ClientGoal
from objectgrabber.sdk.errors import ManipFailed
from schemas import keys
from schemas.codes import GoalStatus, ManipTask, ObjectId, PerceptionSource
from schemas.coordinator import CoordinatorFeedback, CoordinatorGoal, CoordinatorResult
from schemas.geometry import Pose, PoseStamped

FeedbackCallback = Callable[[CoordinatorFeedback], None]


class Coordinator:
    """Client of ``grabber/<fleet>/coordinator``; methods block until the task ends.

    Failures raise :class:`ManipFailed` carrying the coordinator's result (its
    ``manip_return_code`` and the layers' codes); ``feedback`` receives each stage.
    """

    def __init__(
        self,
        session: zenoh.Session,
        fleet: str,
        feedback: FeedbackCallback | None = None,
        timeout: float = 900.0,
    ) -> None:
        self.fleet = fleet
        self.feedback = feedback
        self.timeout = timeout
        self._client: ActionClient[CoordinatorGoal, CoordinatorResult] = ActionClient(
            session,
            keys.service_key(fleet, keys.COORDINATOR),
            CoordinatorResult,
            CoordinatorFeedback,
        )
        self._current: ClientGoal[CoordinatorResult] | None = None

    def send(self, goal: CoordinatorGoal) -> CoordinatorResult:
        """Send any goal and wait; raise :class:`ManipFailed` unless it SUCCEEDED."""
        self._current = self._client.send_goal(goal, self.feedback)
        try:
            outcome = self._current.result(self.timeout)
        finally:
            self._current = None
        if outcome.status != GoalStatus.SUCCEEDED:
            raise ManipFailed(outcome.result, outcome.status)
        return outcome.result

    def find(self, object_id: int) -> PoseStamped:
        """Where ``object_id`` rests on the table (its best fit), in ``system_ref_frame``."""
        result = self.send(CoordinatorGoal(int(ManipTask.GET_PICKUP_POSE), object_id))
        assert result.object_pose is not None
        return result.object_pose

    def find_surface(self) -> PoseStamped:
        """The support surface's centre (its z is the surface height [m])."""
        result = self.send(
            CoordinatorGoal(int(ManipTask.FIND_TABLE_SURFACE), int(ObjectId.TABLE_SURFACE))
        )
        assert result.object_pose is not None
        return result.object_pose

    def on_table(self, object_id: int, x: float, y: float, yaw: float = 0.0) -> PoseStamped:
        """The pose of ``object_id`` resting upright on the support surface at (x, y) [m] with
        ``yaw`` [rad]: the surface height the camera finds plus the object's half height."""
        from objectgrabber.transforms import yaw_pose
        from robots.catalogue import load_object_catalogue

        spec = load_object_catalogue()[object_id]
        surface = self.find_surface().pose.position.z
        return PoseStamped(yaw_pose(x, y, surface + spec.top, yaw))

    def grab(
        self, object_id: int, at: PoseStamped | Pose | None = None, speed_factor: float = 1.0
    ) -> CoordinatorResult:
        """Pick ``object_id`` up: found by the camera, or at ``at`` when given (BLIND_MANIP)."""
        return self.send(self._goal(ManipTask.GRAB_OBJECT, object_id, at, None, 0, speed_factor))

    def drop_off(
        self, object_id: int, to: PoseStamped | Pose, speed_factor: float = 1.0
    ) -> CoordinatorResult:
        """Put the held ``object_id`` down at ``to``; the result says where it was seen."""
        return self.send(self._goal(ManipTask.DROPOFF_OBJECT, object_id, None, to, 0, speed_factor))

    def move(
        self,
        object_id: int,
        to: PoseStamped | Pose,
        at: PoseStamped | Pose | None = None,
        speed_factor: float = 1.0,
    ) -> CoordinatorResult:
        """Find ``object_id`` (or take it at ``at``), grab it, drop it off at ``to``, look."""
        return self.send(self._goal(ManipTask.MANIP_OBJECT, object_id, at, to, 0, speed_factor))

    def stack(
        self,
        object_id: int,
        on: int,
        to: PoseStamped | Pose | None = None,
        speed_factor: float = 1.0,
    ) -> CoordinatorResult:
        """Put ``object_id`` on top of the best-fit object of ID ``on`` on the table (x, y, yaw
        from ``to`` when given, else from the object below)."""
        return self.send(self._goal(ManipTask.MANIP_OBJECT, object_id, None, to, on, speed_factor))

    def move_to_pre_pose(self, speed_factor: float = 1.0) -> CoordinatorResult:
        """The arm to its waiting pose, out of the camera's view."""
        return self.send(
            CoordinatorGoal(int(ManipTask.MOVE_TO_PRE_POSE), speed_factor=speed_factor)
        )

    def cancel(self) -> None:
        """Cancel the running goal (from another thread)."""
        if self._current is not None:
            self._current.cancel()
        else:
            self._client.cancel("")

    @staticmethod
    def _goal(
        task: ManipTask,
        object_id: int,
        at: PoseStamped | Pose | None,
        to: PoseStamped | Pose | None,
        stack_on: int,
        speed_factor: float,
    ) -> CoordinatorGoal:
        source = PerceptionSource.PCL_VISION if at is None else PerceptionSource.BLIND_MANIP
        return CoordinatorGoal(
            int(task),
            object_id,
            int(source),
            pickup_frame=_stamped(at),
            dropoff_frame=_stamped(to),
            stack_on=stack_on,
            speed_factor=speed_factor,
        )


def _stamped(pose: PoseStamped | Pose | None) -> PoseStamped | None:
    if pose is None or isinstance(pose, PoseStamped):
        return pose
    return PoseStamped(pose)

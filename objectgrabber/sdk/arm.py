"""``ArmMotionCommander``: the cart_move SDK, with the original's method names.

Planning methods return the plan's result (``plan_id``, ``computed_arrival_time`` [s],
``q_arm``); :meth:`execute_planned_path` runs a plan. A non-SUCCESS result raises
:class:`MotionFailed` with cart_move's code.
"""

from __future__ import annotations

from collections.abc import Sequence

import zenoh

from objectgrabber.bus.action import ActionClient
from objectgrabber.sdk.errors import MotionFailed
from schemas import keys
from schemas.cart_move import CartMoveFeedback, CartMoveGoal, CartMoveResult
from schemas.codes import CartCommand, GoalStatus
from schemas.geometry import Header, Point, Pose, PoseStamped


class ArmMotionCommander:
    """Client of ``grabber/<fleet>/cart_move``."""

    def __init__(self, session: zenoh.Session, fleet: str, timeout: float = 300.0) -> None:
        self.timeout = timeout
        self._client: ActionClient[CartMoveGoal, CartMoveResult] = ActionClient(
            session, keys.service_key(fleet, keys.CART_MOVE), CartMoveResult, CartMoveFeedback
        )

    def send(self, goal: CartMoveGoal) -> CartMoveResult:
        """Run one cart_move command; raise :class:`MotionFailed` unless it SUCCEEDED."""
        outcome = self._client.run(goal, timeout=self.timeout)
        if outcome.status != GoalStatus.SUCCEEDED:
            raise MotionFailed(outcome.result.return_code, outcome.result.message)
        return outcome.result

    def _plan(self, code: CartCommand, **fields: object) -> CartMoveResult:
        return self.send(CartMoveGoal(int(code), **fields))  # type: ignore[arg-type]

    def get_tool_pose(self, frame_id: str = "system_ref_frame") -> PoseStamped:
        """The generic gripper frame's pose in ``frame_id``."""
        stamped = PoseStamped(Pose(Point(0.0, 0.0, 0.0)), Header(frame_id))
        result = self._plan(CartCommand.GET_TOOL_POSE, des_pose_gripper=stamped)
        assert result.current_pose_gripper is not None
        return result.current_pose_gripper

    def get_q_data(self) -> list[float]:
        """The arm's joint positions [rad]."""
        return self._plan(CartCommand.GET_Q_DATA).q_arm

    def plan_move_to_waiting_pose(
        self, q_start: Sequence[float] = (), speed_factor: float = 1.0
    ) -> CartMoveResult:
        """Plan a joint-space move to the waiting pose."""
        return self._plan(
            CartCommand.PLAN_PATH_CURRENT_TO_WAITING_POSE,
            q_start=list(q_start),
            speed_factor=speed_factor,
        )

    def plan_jspace_path_current_to_cart_gripper_pose(
        self, pose: PoseStamped, q_start: Sequence[float] = (), speed_factor: float = 1.0
    ) -> CartMoveResult:
        """Plan a joint-space move that ends with the gripper at ``pose``."""
        return self._plan(
            CartCommand.PLAN_JSPACE_PATH_CURRENT_TO_CART_GRIPPER_POSE,
            des_pose_gripper=pose,
            q_start=list(q_start),
            speed_factor=speed_factor,
        )

    def plan_path_current_to_goal_gripper_pose(
        self, pose: PoseStamped, q_start: Sequence[float] = (), speed_factor: float = 1.0
    ) -> CartMoveResult:
        """Plan a straight-line move of the gripper to ``pose``."""
        return self._plan(
            CartCommand.PLAN_PATH_CURRENT_TO_GOAL_GRIPPER_POSE,
            des_pose_gripper=pose,
            q_start=list(q_start),
            speed_factor=speed_factor,
        )

    def plan_path_current_to_goal_dp_xyz(
        self, dp: Sequence[float], q_start: Sequence[float] = (), speed_factor: float = 1.0
    ) -> CartMoveResult:
        """Plan a straight-line displacement [dx, dy, dz] [m] of the gripper."""
        return self._plan(
            CartCommand.PLAN_PATH_CURRENT_TO_GOAL_DP_XYZ,
            arm_dp=list(dp),
            q_start=list(q_start),
            speed_factor=speed_factor,
        )

    def plan_jspace_path_current_to_qgoal(
        self, q_goal: Sequence[float], q_start: Sequence[float] = (), speed_factor: float = 1.0
    ) -> CartMoveResult:
        """Plan a joint-space move to ``q_goal`` [rad]."""
        return self._plan(
            CartCommand.PLAN_JSPACE_PATH_CURRENT_TO_QGOAL,
            q_goal=list(q_goal),
            q_start=list(q_start),
            speed_factor=speed_factor,
        )

    def time_rescale_planned_trajectory(self, stretch: float, plan_id: str = "") -> CartMoveResult:
        """Stretch a plan's timing by ``stretch`` (> 1 slower)."""
        return self._plan(
            CartCommand.TIME_RESCALE_PLANNED_TRAJECTORY,
            time_scale_stretch_factor=stretch,
            plan_id=plan_id,
        )

    def execute_planned_path(self, plan_id: str = "") -> CartMoveResult:
        """Execute a plan (empty: the latest) and wait until the arm arrives."""
        return self._plan(CartCommand.EXECUTE_PLANNED_PATH, plan_id=plan_id)

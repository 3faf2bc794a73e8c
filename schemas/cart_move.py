"""cart_move action messages (Cartesian and joint-space motion of the arm)."""

from __future__ import annotations

from typing import Annotated

import msgspec

from schemas.geometry import Finite, PoseStamped
from schemas.object_grabber import SpeedFactor

#: Joins plan ids in EXECUTE_PLANNED_PATH's ``plan_id``: ``"a+b"`` runs plan a, then plan b, as
#: one trajectory (no hand-off between them); each must start where the one before it ends.
PLAN_CHAIN = "+"
#: Most motions a ``then`` chain may add to a planning goal.
MAX_THEN = 20


class CartMoveGoal(msgspec.Struct, forbid_unknown_fields=True):
    """A cart_move command; see :class:`schemas.codes.CartCommand`.

    ``arm_dp`` is a Cartesian displacement [m]; ``q_goal`` / ``q_start`` are arm joints [rad]
    (``q_start`` plans from these joints instead of the current ones). EXECUTE_PLANNED_PATH
    runs ``plan_id`` (empty: the latest plan), or the plans ``"a+b+…"`` back to back.

    ``planning_budget`` [s] bounds the search around obstacles of a joint-space plan (ends
    NOT_FINISHED_BEFORE_TIMEOUT when it runs out). ``object_pose`` is the pose of the object the
    motion grasps or places: only the model found there may touch the gripper (and, held, the
    surface it is put on); without it any movable model may touch the gripper near a straight
    line's ends.

    ``then`` (planning commands only) plans more motions in the same request, each from the end
    of the one before (their ``q_start`` empty, no ``then`` of their own; at most
    :data:`MAX_THEN`), against the same scene: one round trip and one scene query for a task's
    motions. The result's ``plans`` holds each motion's result in order; see
    :class:`CartMoveResult`.
    """

    command_code: int
    des_pose_gripper: PoseStamped | None = None
    arm_dp: list[Finite] = []
    q_goal: list[Finite] = []
    q_start: list[Finite] = []
    time_scale_stretch_factor: Annotated[float, msgspec.Meta(gt=0.0, le=100.0)] = 1.0
    speed_factor: SpeedFactor = 1.0
    plan_id: str = ""
    planning_budget: Annotated[float, msgspec.Meta(gt=0.0, le=60.0)] = 1.0
    object_pose: PoseStamped | None = None
    then: Annotated[list[CartMoveGoal], msgspec.Meta(max_length=MAX_THEN)] = []


class CartMoveResult(msgspec.Struct):
    """A cart_move result; ``computed_arrival_time`` [s] is the plan's duration.

    For a goal with ``then``: ``plans`` holds one result per motion planned, in order (the
    ones before a failure when a motion fails: ``len(plans)`` is the failed motion's index);
    on success ``plan_id`` is the chain ``"a+b+…"`` (executable as it is), the duration their
    sum, ``q_arm`` and ``current_pose_gripper`` the last motion's end. Empty otherwise.
    """

    return_code: int
    message: str = ""
    plan_id: str = ""
    computed_arrival_time: float = 0.0
    q_arm: list[float] = []
    current_pose_gripper: PoseStamped | None = None
    plans: list[CartMoveResult] = []


class CartMoveFeedback(msgspec.Struct):
    """Execution progress (0–1) and simulated time since the start [s]."""

    progress: float
    time: float = 0.0
    message: str = ""

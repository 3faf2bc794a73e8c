"""coordinator action messages: find, grab, drop off and stack objects by their ID alone.

The coordinator (``grabber/<fleet>/coordinator``) takes one task-level goal — "move the object
with this code to that pose" — and does the perception (object_finder), the grasp and the
drop-off (object_grabber) itself. Codes: :class:`schemas.codes.ManipTask`,
:class:`schemas.codes.PerceptionSource`, :class:`schemas.codes.ManipReturn`,
:class:`schemas.codes.ManipFeedback`. See docs/coordinator.md.
"""

from __future__ import annotations

import msgspec

from schemas.geometry import PoseStamped
from schemas.object_grabber import SpeedFactor


class CoordinatorGoal(msgspec.Struct, forbid_unknown_fields=True):
    """A ManipTask goal.

    ``object_code``: the catalogue ID of the object to find or move. ``perception_source``:
    PCL_VISION 1 finds the object, BLIND_MANIP 2 takes ``pickup_frame`` as given.
    ``dropoff_frame``: where the object should end (its z is used as given unless ``stack_on``
    sets it). ``gripper_goal_frame``: the gripper pose of CART_MOVE_TO_GRIPPER_POSE.
    ``stack_on``: an object ID (0: none) — the drop-off goes on top of the best-fit object of
    that ID resting on the surface. ``speed_factor`` scales motion speed (as object_grabber's).
    """

    action_code: int
    object_code: int = 0
    perception_source: int = 1
    pickup_frame: PoseStamped | None = None
    dropoff_frame: PoseStamped | None = None
    gripper_goal_frame: PoseStamped | None = None
    stack_on: int = 0
    speed_factor: SpeedFactor = 1.0


class CoordinatorResult(msgspec.Struct):
    """The outcome: the coordinator's own code and those of the layers it called (−1: not
    called); ``object_pose``: where the object was found, or where it was seen after a drop-off;
    ``des_gripper_pose``: unused placeholder kept from the original interface (the gripper
    goal of CART_MOVE_TO_GRIPPER_POSE when given)."""

    manip_return_code: int
    object_grabber_return_code: int = -1
    object_finder_return_code: int = -1
    object_pose: PoseStamped | None = None
    des_gripper_pose: PoseStamped | None = None
    message: str = ""


class CoordinatorFeedback(msgspec.Struct):
    """What the coordinator is doing (:class:`schemas.codes.ManipFeedback`), the object
    grabber's stage when it is the one working, and the task's progress (0–1)."""

    feedback_status: int
    stage: str = ""
    progress: float = 0.0
    message: str = ""

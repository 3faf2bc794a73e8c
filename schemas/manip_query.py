"""manip_query: grasp knowledge for (gripper, object).

Returned poses are the **object frame relative to the generic gripper frame**, ``T_grip_obj``. For
an object pose ``T_ref_obj`` the gripper target is ``T_ref_grip = T_ref_obj · inv(T_grip_obj)``.
The same three relative poses (approach, grasp, depart) serve placing: apply them to the *desired*
object pose to get the drop-off approach, place and depart poses.
"""

from __future__ import annotations

import msgspec

from schemas.geometry import Pose


class ManipQueryRequest(msgspec.Struct, forbid_unknown_fields=True):
    """A question about one gripper and one object; ``-1`` options mean the first available."""

    object_id: int
    gripper_id: int
    query_code: int
    grasp_option: int = 0
    approach_option: int = -1
    depart_option: int = -1


class ManipQueryReply(msgspec.Struct):
    """Strategies (default first) or key-pose options; pose *i* of each kind belong together."""

    valid_reply: bool
    grasp_strategy_options: list[int] = []
    gripper_pose_options: list[Pose] = []

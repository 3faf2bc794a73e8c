"""The object-manipulation query service: grasp knowledge for (gripper ID, object ID).

Key poses are the object frame in the generic gripper frame (``T_grip_obj``); the gripper target
for an object pose ``T_ref_obj`` is ``T_ref_obj · inv(T_grip_obj)``, for picking (current object
pose) and placing (desired object pose) alike. See :mod:`services.manip_query.knowledge`.
"""

from services.manip_query.errors import (
    InvalidRequestError,
    ManipQueryError,
    UnknownGripperError,
    UnknownObjectError,
)
from services.manip_query.knowledge import answer

__all__ = [
    "InvalidRequestError",
    "ManipQueryError",
    "UnknownGripperError",
    "UnknownObjectError",
    "answer",
]

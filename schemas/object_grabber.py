"""object_grabber action messages (task-level goals)."""

from __future__ import annotations

import msgspec

from schemas.geometry import Finite, PoseStamped


class ObjectGrabberGoal(msgspec.Struct, forbid_unknown_fields=True):
    """A task: see :class:`schemas.codes.ActionCode`; ``speed_factor`` scales motion speed."""

    action_code: int
    object_id: int = 0
    object_frame: PoseStamped | None = None
    grasp_option: int = 0
    speed_factor: Finite = 1.0


class ObjectGrabberResult(msgspec.Struct):
    """Result: :class:`schemas.codes.GrabberReturn` code; ``computed_move_time`` [s]."""

    return_code: int
    message: str = ""
    computed_move_time: float = 0.0


class ObjectGrabberFeedback(msgspec.Struct):
    """The stage being worked on (approach, descend, grasp, depart, …) and progress (0–1)."""

    stage: str
    progress: float
    message: str = ""

"""object_grabber action messages (task-level goals)."""

from __future__ import annotations

from typing import Annotated

import msgspec

from schemas.geometry import PoseStamped

#: Slowest and fastest speed scale (slower: a 5 s motion takes over 8 min; ruckig refuses
#: trajectories longer than about 2 h).
MIN_SPEED_FACTOR = 0.01
MAX_SPEED_FACTOR = 4.0
#: A speed scale: velocity × f, acceleration × f², jerk × f³ (0.01 ≤ f ≤ 4).
SpeedFactor = Annotated[float, msgspec.Meta(ge=MIN_SPEED_FACTOR, le=MAX_SPEED_FACTOR)]


class ObjectGrabberGoal(msgspec.Struct, forbid_unknown_fields=True):
    """A task: see :class:`schemas.codes.ActionCode`; ``speed_factor`` scales motion speed."""

    action_code: int
    object_id: int = 0
    object_frame: PoseStamped | None = None
    grasp_option: int = 0
    speed_factor: SpeedFactor = 1.0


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

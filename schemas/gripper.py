"""Generic gripper service messages."""

from __future__ import annotations

import msgspec

from schemas.geometry import Finite


class GripperRequest(msgspec.Struct, forbid_unknown_fields=True):
    """A generic gripper command; ``test_*_val`` are used by GRASP_W_PARAMS."""

    cmd_code: int
    test_upper_val: Finite = 0.0
    test_lower_val: Finite = 0.0


class GripperReply(msgspec.Struct):
    """``success`` is the truth of the command; ``holding`` whether an object is held now."""

    success: bool
    holding: bool
    message: str = ""

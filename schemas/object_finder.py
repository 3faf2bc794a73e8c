"""object_finder service messages (provisional copy of the contract; replaced at merge)."""

from __future__ import annotations

import msgspec

from schemas.geometry import Finite, PoseStamped


class ObjectFinderRequest(msgspec.Struct, forbid_unknown_fields=True):
    """Find ``object_id`` (1002: the support surface; 0: everything on it)."""

    object_id: int
    surface_ht: Finite | None = None


class FoundObject(msgspec.Struct):
    """One match: its ID, pose and RMS distance of its points to the model [m]."""

    object_id: int
    object_pose: PoseStamped
    fit_error: float = 0.0


class ObjectFinderReply(msgspec.Struct):
    """What was found; ``object_pose`` is the best match (or the surface's centre)."""

    found_object_code: int
    object_pose: PoseStamped | None = None
    objects: list[FoundObject] = []
    surface_ht: float | None = None
    message: str = ""

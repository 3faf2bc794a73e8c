"""object_finder messages: find catalogue objects, or the support surface, in the camera's view.

``found_object_code`` takes :class:`schemas.codes.FindCode` values; poses are in
``system_ref_frame``, in the catalogue's object frame, yaw folded by the object's symmetry.
"""

from __future__ import annotations

from typing import Annotated

import msgspec

from schemas.geometry import PoseStamped

Height = Annotated[float, msgspec.Meta(ge=-10.0, le=10.0)]


class FindRequest(msgspec.Struct, forbid_unknown_fields=True):
    """Find ``object_id`` (0: every catalogue object; 1002 TABLE_SURFACE: the support surface).

    ``surface_ht`` [m, in ``system_ref_frame``] picks the horizontal plane nearest to it; null:
    the largest one above the floor.
    """

    object_id: Annotated[int, msgspec.Meta(ge=0, le=2**31 - 1)]
    surface_ht: Height | None = None


class FoundObject(msgspec.Struct):
    """One object seen resting on the surface; ``fit_error`` [m]: RMS distance of its points to
    the model."""

    object_id: int
    object_pose: PoseStamped
    fit_error: float


class FindReply(msgspec.Struct):
    """What was found: best fit first in ``objects``; ``object_pose`` is the first one (or the
    surface's centre for TABLE_SURFACE); ``surface_ht`` [m] the support surface's height."""

    found_object_code: int
    object_pose: PoseStamped | None = None
    objects: list[FoundObject] = []
    surface_ht: float | None = None
    message: str = ""

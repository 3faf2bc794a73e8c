"""Frames service messages (tf2's ``lookup_transform(target, source)``)."""

from __future__ import annotations

import msgspec


class FrameRequest(msgspec.Struct, forbid_unknown_fields=True):
    """Ask for the pose of ``source_frame`` in ``target_frame``; the reply is a TransformStamped."""

    target_frame: str
    source_frame: str

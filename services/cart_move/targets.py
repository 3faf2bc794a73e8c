"""Intended contacts that name their target: which model a grasp or a place is about.

The object grabber passes the pose of the object it grasps or places (cart_move's
``object_pose``). Only the model found at that pose may touch the gripper; while the arm holds
an object, only what the object rests on at that pose (the table, or the block below when
stacking) may touch it. Every other model is an obstacle, movable or not.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from objectgrabber import transforms as tf
from services.cart_move.world import Obstacle, model_of

#: Farthest a model's origin may be from the given object pose to be its target [m].
TARGET_RADIUS = 0.03
#: How far below the object pose a supporting surface may be [m] and how far beyond a support's
#: edge the object's centre may lie [m].
SUPPORT_DEPTH = 0.15
SUPPORT_MARGIN = 0.01


def target_model(parts: Sequence[Obstacle], movable: set[str], pose: np.ndarray) -> str:
    """The movable model whose origin is nearest the object pose ``pose`` (4×4 world), within
    :data:`TARGET_RADIUS` ("" when none is there)."""
    found = [
        (float(np.linalg.norm(part.pose[:3, 3] - pose[:3, 3])), model_of(part.name))
        for part in parts
        if model_of(part.name) in movable
    ]
    near = [item for item in found if item[0] <= TARGET_RADIUS]
    return min(near)[1] if near else ""


def supports(parts: Sequence[Obstacle], pose: np.ndarray, exclude: str = "") -> set[str]:
    """The models with a part right under the object pose ``pose`` (4×4 world): its top face
    within :data:`SUPPORT_DEPTH` below the pose and the pose over its footprint."""
    found: set[str] = set()
    point = pose[:3, 3]
    for part in parts:
        model = model_of(part.name)
        if model == exclude:
            continue
        local = (tf.inverse(part.pose) @ np.append(point, 1.0))[:3]
        if part.shape == "box":
            half = np.asarray(part.size, dtype=float) / 2.0
            over = bool(np.all(np.abs(local[:2]) <= half[:2] + SUPPORT_MARGIN))
            top = half[2]
        else:
            over = float(np.hypot(local[0], local[1])) <= part.size[0] / 2.0 + SUPPORT_MARGIN
            top = part.size[1] / 2.0
        if over and 0.0 <= local[2] - top <= SUPPORT_DEPTH:
            found.add(model)
    return found

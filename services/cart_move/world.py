"""The world as data for collision checking: boxes and cylinders with poses, and held objects.

Sizes follow the simulator's ``spawn_model`` convention: a box is [x, y, z] m (full extents), a
cylinder [diameter, height] m along its z. Poses are 4×4 transforms in ``world``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from services.cart_move.errors import MotionError
from services.cart_move.poses import Pose, translation

Shape = Literal["box", "cylinder"]

#: The cafe table of the example world (the Gazebo ``cafe_table`` model): top, column, foot.
TABLE_TOP_SIZE = 0.913  # [m] square
TABLE_TOP_HEIGHT = 0.775  # [m] z of the top surface
TABLE_TOP_THICKNESS = 0.04  # [m]
TABLE_COLUMN_SIZE = (0.042, 0.042, 0.74)  # [m]
TABLE_FOOT_SIZE = (0.56, 0.56, 0.04)  # [m]


@dataclass(frozen=True)
class Obstacle:
    """A fixed box or cylinder named ``name`` (a simulator model name or a part of one)."""

    name: str
    shape: Shape
    size: tuple[float, ...]
    pose: Pose = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        check_shape(self.name, self.shape, self.size)


@dataclass(frozen=True)
class AttachedObject:
    """An object held by the gripper: its shape and its pose relative to the tool frame."""

    name: str
    shape: Shape
    size: tuple[float, ...]
    T_tool_object: Pose = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        check_shape(self.name, self.shape, self.size)


def check_shape(name: str, shape: str, size: Sequence[float]) -> None:
    """Raise :class:`MotionError` unless ``size`` fits ``shape`` (box 3, cylinder 2 values)."""
    expected = {"box": 3, "cylinder": 2}
    if shape not in expected:
        raise MotionError(f"{name}: unknown shape {shape!r}, expected 'box' or 'cylinder'")
    if len(size) != expected[shape] or not all(float(s) > 0 for s in size):
        raise MotionError(
            f"{name}: a {shape} needs {expected[shape]} positive sizes "
            f"({'[x, y, z]' if shape == 'box' else '[diameter, height]'} m), got {list(size)}"
        )


def cafe_table(x: float = 0.85, y: float = 0.0, name: str = "table") -> list[Obstacle]:
    """The example world's cafe table centred at (``x``, ``y``) [m] on the floor (z = 0).

    Parts are named ``<name>`` (the top), ``<name>/column`` and ``<name>/foot``; contact rules
    that name ``<name>`` apply to every part.
    """
    top_z = TABLE_TOP_HEIGHT - TABLE_TOP_THICKNESS / 2.0
    return [
        Obstacle(
            name,
            "box",
            (TABLE_TOP_SIZE, TABLE_TOP_SIZE, TABLE_TOP_THICKNESS),
            translation(x, y, top_z),
        ),
        Obstacle(
            f"{name}/column",
            "box",
            TABLE_COLUMN_SIZE,
            translation(x, y, TABLE_COLUMN_SIZE[2] / 2.0),
        ),
        Obstacle(
            f"{name}/foot", "box", TABLE_FOOT_SIZE, translation(x, y, TABLE_FOOT_SIZE[2] / 2.0)
        ),
    ]


def model_of(name: str) -> str:
    """The model an obstacle part belongs to: ``table/column`` → ``table``."""
    return name.split("/", 1)[0]

"""The world as data for collision checking: boxes and cylinders with poses, and held objects.

Sizes follow the simulator's convention (``spawn_model`` and the world files): a box is
[x, y, z] m (full extents), a cylinder [diameter, height] m along its z. Poses are 4×4
transforms in ``world``. :func:`obstacles_from_world` reads the simulator's world file
(``robots/worlds/<name>.toml``) so both see the same table.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from objectgrabber.transforms import Matrix, from_rpy, translation
from robots.world_file import WorldSpec, load_world, part_names
from services.cart_move.errors import MotionError

Shape = Literal["box", "cylinder"]

#: Thickness of the slab standing in for the world file's floor plane [m] (top face at z = 0).
GROUND_THICKNESS = 0.1
GROUND_SIZE = 20.0


@dataclass(frozen=True)
class Obstacle:
    """A fixed box or cylinder named ``name`` (a simulator model name or a part of one)."""

    name: str
    shape: Shape
    size: tuple[float, ...]
    pose: Matrix = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        check_shape(self.name, self.shape, self.size)


@dataclass(frozen=True)
class AttachedObject:
    """An object held by the gripper: its shape and its pose relative to the tool frame."""

    name: str
    shape: Shape
    size: tuple[float, ...]
    T_tool_object: Matrix = field(default_factory=lambda: np.eye(4))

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


def obstacles_from_world(
    world: WorldSpec | str = "cafe_table",
    poses: Mapping[str, Matrix] | None = None,
    exclude: Collection[str] = (),
) -> list[Obstacle]:
    """The obstacles of a world file (``robots/worlds/<name>.toml``, or its loaded spec).

    ``poses`` [4×4, world] override the file's first poses (e.g. live poses from the simulator's
    ``get_model_state``); models named in ``exclude`` are left out (e.g. a held object). A
    single-shape model keeps its name; the shapes of a compound model are ``<model>/<part>``
    (:func:`~robots.world_file.part_names`), which contact rules naming ``<model>``
    cover. The floor plane, when the world has one, is a slab
    named ``ground`` whose top face is z = 0.
    """
    spec = load_world(world) if isinstance(world, str) else world
    live = poses or {}
    out: list[Obstacle] = []
    for model in spec.models:
        if model.name in exclude:
            continue
        T_world_model = live.get(model.name)
        if T_world_model is None:
            T_world_model = from_rpy(model.pose.xyz, model.pose.rpy)
        for name, shape in zip(part_names(model), model.shapes, strict=True):
            pose = T_world_model @ from_rpy(shape.xyz, shape.rpy)
            out.append(Obstacle(name, shape.shape, tuple(shape.size), pose))
    if spec.physics.ground and "ground" not in exclude:
        out.append(ground_slab())
    return out


def ground_slab() -> Obstacle:
    """The slab named ``ground`` standing in for the floor plane (top face at z = 0)."""
    size = (GROUND_SIZE, GROUND_SIZE, GROUND_THICKNESS)
    return Obstacle("ground", "box", size, translation(0.0, 0.0, -GROUND_THICKNESS / 2))


def model_of(name: str) -> str:
    """The model an obstacle part belongs to: ``table/column`` → ``table``."""
    return name.split("/", 1)[0]

"""Simulator services (``sim/<operation>``) and gripper hardware services (``hw/<operation>``).

Poses are in the ``world`` frame.
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from schemas.geometry import Finite, Pose

Unit = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
#: Largest size of a spawned model along any axis [m] (the floor the world has is 20 m wide).
MAX_SPAWN_SIZE = 10.0
#: Deepest a spawned model may interpenetrate another body [m] (touching is allowed).
MAX_SPAWN_PENETRATION = 0.001
SpawnSize = Annotated[float, msgspec.Meta(gt=0.0, le=MAX_SPAWN_SIZE)]


class ModelName(msgspec.Struct, forbid_unknown_fields=True):
    """``get_model_state`` / ``delete_model`` request."""

    model_name: str


class ModelState(msgspec.Struct, forbid_unknown_fields=True):
    """A model's pose in ``world`` (``get_model_state`` reply, ``set_model_state`` request)."""

    model_name: str
    pose: Pose


class Empty(msgspec.Struct, forbid_unknown_fields=True):
    """A request with no fields (``list_models``, ``reset``)."""


class ListModels(msgspec.Struct, forbid_unknown_fields=True):
    """``list_models`` request: with ``details``, the shapes of every box / cylinder model too."""

    details: bool = False


class ModelPart(msgspec.Struct):
    """One box (size [x, y, z] m) or cylinder (size [diameter, height] m, along its z) of a
    model at ``pose`` in ``world``: a single-shape model by its name, a composite model's
    shapes as ``<model>/<part>`` (e.g. ``table/top``); ``mass`` [kg] is the whole model's
    (0: static)."""

    model_name: str
    shape: str
    size: list[float]
    mass: float
    pose: Pose


class ModelList(msgspec.Struct):
    """``list_models`` reply; ``details`` only when asked for (the robot is not in them)."""

    models: list[str]
    details: list[ModelPart] = []


class SpawnModel(msgspec.Struct, forbid_unknown_fields=True):
    """Spawn a box (size [x, y, z] m) or cylinder (size [diameter, height] m) of ``mass`` [kg];
    refused (``model_overlap``) where it would sink more than :data:`MAX_SPAWN_PENETRATION`
    into another body."""

    model_name: str
    shape: Literal["box", "cylinder"]
    size: list[SpawnSize]
    mass: Annotated[float, msgspec.Meta(ge=0.0, le=1000.0)]
    pose: Pose
    color: tuple[Unit, Unit, Unit, Unit] = (0.8, 0.3, 0.2, 1.0)


class Snapshot(msgspec.Struct, forbid_unknown_fields=True):
    """Render the scene: image size [px], camera eye and target in ``world`` [m] (empty: auto)."""

    width: Annotated[int, msgspec.Meta(ge=16, le=4096)] = 640
    height: Annotated[int, msgspec.Meta(ge=16, le=4096)] = 480
    eye: list[Finite] = []
    target: list[Finite] = []


class SnapshotReply(msgspec.Struct):
    """A PNG image (base64 in JSON)."""

    png: bytes


class Ok(msgspec.Struct):
    """A plain acknowledgement."""

    ok: bool = True
    message: str = ""


class VacuumCommand(msgspec.Struct, forbid_unknown_fields=True):
    """``hw/vacuum`` request."""

    enable: bool


class VacuumState(msgspec.Struct):
    """Vacuum state; ``holding`` is a model name, ``""`` when none."""

    enabled: bool
    holding: str = ""


class FingersCommand(msgspec.Struct, forbid_unknown_fields=True):
    """``hw/fingers`` request: target gap [m] and force cap [N]."""

    position: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
    max_effort: Annotated[float, msgspec.Meta(ge=0.0, le=1000.0)] = 20.0


class FingersState(msgspec.Struct):
    """Fingers state: gap [m]; ``stalled`` when stopped on something before the target."""

    position: float
    stalled: bool = False
    target: float = 0.0
    moving: bool = False


class HardwareState(msgspec.Struct):
    """``hw/state`` publication: what the gripper hardware is doing and holding."""

    vacuum: VacuumState | None = None
    fingers: FingersState | None = None

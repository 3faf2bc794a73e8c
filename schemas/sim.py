"""Simulator services (``sim/<operation>``) and gripper hardware services (``hw/<operation>``).

Poses are in the ``world`` frame.
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from schemas.geometry import Finite, Pose

Unit = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
Positive = Annotated[float, msgspec.Meta(gt=0.0, le=100.0)]


class ModelName(msgspec.Struct, forbid_unknown_fields=True):
    """``get_model_state`` / ``delete_model`` request."""

    model_name: str


class ModelState(msgspec.Struct, forbid_unknown_fields=True):
    """A model's pose in ``world`` (``get_model_state`` reply, ``set_model_state`` request)."""

    model_name: str
    pose: Pose


class Empty(msgspec.Struct, forbid_unknown_fields=True):
    """A request with no fields (``list_models``, ``reset``)."""


class ModelList(msgspec.Struct):
    """``list_models`` reply."""

    models: list[str]


class SpawnModel(msgspec.Struct, forbid_unknown_fields=True):
    """Spawn a box (size [x, y, z] m) or cylinder (size [diameter, height] m) of ``mass`` [kg]."""

    model_name: str
    shape: Literal["box", "cylinder"]
    size: list[Positive]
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

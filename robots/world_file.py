"""World files as data: ``robots/worlds/<world>.toml`` loaded into typed structs.

A world file holds the physics settings and the models placed around the robot::

    name = "cafe_table"
    [physics]
    rate = 240.0                   # [Hz]
    gravity = [0.0, 0.0, -9.81]    # [m/s^2]
    ground = true                  # an infinite floor plane at z = 0 (not a model)

    [[models]]
    name = "toy_block"
    mass = 0.1                     # [kg]; 0 makes the model static
    friction = 1.0                 # lateral friction coefficient (PyBullet multiplies both sides')
    pose = { xyz = [0.5, -0.35, 0.7925], rpy = [0.0, 0.0, 2.0011] }   # [m], [rad], in world
    shapes = [{ shape = "box", size = [0.2, 0.035, 0.035], color = [0.9, 0.3, 0.1, 1.0] }]

    [camera]                       # optional: a fixed depth camera (docs/perception.md)
    eye = [1.45, -0.2, 1.55]       # [m], in world
    target = [0.6, -0.2, 0.775]    # [m]: the optical axis passes through it

Each shape is a ``box`` (size [x, y, z] m) or a ``cylinder`` along its z (size [diameter, height]
m), placed at ``xyz`` / ``rpy`` in the model frame (default: the model origin). A shape of a
model with several may have a ``name``: the part is then ``<model>/<name>`` (e.g. ``table/top``)
in ``sim/list_models`` details and in cart_move's collision messages, else ``<model>/<index>``.
A model with mass has its centre of mass at the model origin. Models are loaded in file order,
after the robot.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

import msgspec


class WorldFileError(Exception):
    """A world file is missing or malformed."""


#: The folder of the world files (package data of ``robots.worlds``).
WORLDS_DIR = Path(str(resources.files("robots.worlds")))

NonNegative = Annotated[float, msgspec.Meta(ge=0.0)]
Unit = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
Finite = Annotated[float, msgspec.Meta(ge=-1e6, le=1e6)]
Vector3 = Annotated[list[Finite], msgspec.Meta(min_length=3, max_length=3)]

#: Number of size values per shape kind.
SIZE_LENGTHS = {"box": 3, "cylinder": 2}


class ShapeSpec(msgspec.Struct, forbid_unknown_fields=True):
    """A collision and visual shape: box size [x, y, z] m or cylinder size [diameter, height] m."""

    shape: Literal["box", "cylinder"]
    size: list[float]
    name: str = ""
    xyz: Vector3 = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])
    rpy: Vector3 = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])
    color: tuple[Unit, Unit, Unit, Unit] = (0.7, 0.7, 0.7, 1.0)

    def __post_init__(self) -> None:
        expected = SIZE_LENGTHS[self.shape]
        if len(self.size) != expected:
            what = "[x, y, z]" if self.shape == "box" else "[diameter, height]"
            raise ValueError(
                f"a {self.shape} needs {expected} size values {what} [m], got {len(self.size)}"
            )
        if not all(0.0 < s <= 100.0 for s in self.size):
            raise ValueError(f"shape sizes must be in (0, 100] m, got {self.size}")


class ModelPose(msgspec.Struct, forbid_unknown_fields=True):
    """A pose in ``world``: position [m] and roll-pitch-yaw [rad] (fixed axes x, y, z)."""

    xyz: Vector3
    rpy: Vector3 = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])


class ModelSpec(msgspec.Struct, forbid_unknown_fields=True):
    """A rigid model: name, mass [kg] (0 = static), lateral friction, first pose and shapes."""

    name: str
    pose: ModelPose
    shapes: Annotated[list[ShapeSpec], msgspec.Meta(min_length=1)]
    mass: Annotated[float, msgspec.Meta(ge=0.0, le=1000.0)] = 0.0
    friction: NonNegative = 0.5
    #: Torsional friction factor (PyBullet multiplies both bodies' values, as for ``friction``).
    spinning_friction: NonNegative = 0.0


def part_names(model: ModelSpec) -> list[str]:
    """The names of a model's shapes: the model's own for a single shape, else
    ``<model>/<shape name or index>``."""
    if len(model.shapes) == 1:
        return [model.name]
    return [f"{model.name}/{shape.name or index}" for index, shape in enumerate(model.shapes)]


class PhysicsSpec(msgspec.Struct, forbid_unknown_fields=True):
    """Physics rate [Hz], gravity [m/s^2], whether there is a floor plane at z = 0, and Bullet's
    contact breaking threshold [m]: how far apart two shapes may drift before a cached contact
    point is dropped (Bullet's default 0.02 keeps points whose normals went stale)."""

    rate: Annotated[float, msgspec.Meta(gt=0.0, le=10000.0)] = 240.0
    gravity: Vector3 = msgspec.field(default_factory=lambda: [0.0, 0.0, -9.81])
    ground: bool = True
    contact_breaking_threshold: Annotated[float, msgspec.Meta(gt=0.0, le=0.1)] = 0.02


class DepthNoiseSpec(msgspec.Struct, forbid_unknown_fields=True):
    """Axial depth noise σ(z) = ``sigma_base`` + ``sigma_quadratic`` (z − ``z_offset``)² [m] (a
    Kinect's, Nguyen, Izadi & Lovell 2012), drawn from a generator seeded with ``seed`` and the
    fleet's name; depths are then rounded to ``quantum`` [m]."""

    sigma_base: NonNegative = 0.0012
    sigma_quadratic: NonNegative = 0.0019
    z_offset: NonNegative = 0.4
    quantum: Annotated[float, msgspec.Meta(gt=0.0, le=0.1)] = 0.001
    seed: Annotated[int, msgspec.Meta(ge=0, le=2**31 - 1)] = 0


class CameraSpec(msgspec.Struct, forbid_unknown_fields=True):
    """A depth camera fixed in the world: at ``eye`` [m] looking at ``target`` [m] (both in
    ``world``), ``width`` × ``height`` px with focal length ``focal`` [px] (fx = fy, principal point
    at the image centre), returns between ``min_range`` and ``max_range`` [m] along the optical
    axis, and its noise."""

    eye: Vector3
    target: Vector3
    width: Annotated[int, msgspec.Meta(ge=16, le=4096)] = 640
    height: Annotated[int, msgspec.Meta(ge=16, le=4096)] = 480
    focal: Annotated[float, msgspec.Meta(gt=1.0, le=1e5)] = 525.0
    min_range: Annotated[float, msgspec.Meta(gt=0.0, le=100.0)] = 0.5
    max_range: Annotated[float, msgspec.Meta(gt=0.0, le=60.0)] = 4.0
    noise: DepthNoiseSpec = msgspec.field(default_factory=DepthNoiseSpec)

    def __post_init__(self) -> None:
        if self.min_range >= self.max_range:
            raise ValueError(
                f"camera min_range {self.min_range} m must be below max_range {self.max_range} m"
            )
        if sum((a - b) ** 2 for a, b in zip(self.eye, self.target, strict=True)) < 1e-6:
            raise ValueError(f"camera eye and target are both {self.eye}: expected apart")
        if self.max_range / self.noise.quantum >= 2**16:
            raise ValueError(
                f"camera max_range {self.max_range} m does not fit 16 bits of "
                f"{self.noise.quantum} m; expected max_range < {self.noise.quantum * 2**16:.1f} m"
            )


class WorldSpec(msgspec.Struct, forbid_unknown_fields=True):
    """A world: physics settings, models and an optional depth camera."""

    name: str
    description: str = ""
    physics: PhysicsSpec = msgspec.field(default_factory=PhysicsSpec)
    models: list[ModelSpec] = []
    camera: CameraSpec | None = None

    def __post_init__(self) -> None:
        names = [m.name for m in self.models]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"model names must be unique, repeated: {', '.join(duplicates)}")


def known_worlds() -> list[str]:
    """Names of the world files in ``robots/worlds``."""
    return sorted(p.stem for p in WORLDS_DIR.glob("*.toml"))


def load_world(world: str | Path) -> WorldSpec:
    """Load a world by name (``robots/worlds/<name>.toml``) or from a file path."""
    path = Path(world)
    if path.suffix != ".toml":
        path = WORLDS_DIR / f"{world}.toml"
    if not path.is_file():
        raise WorldFileError(
            f"no world file {str(world)!r}; known worlds: "
            f"{', '.join(known_worlds())} (or give a path to a .toml file)"
        )
    try:
        return msgspec.convert(tomllib.loads(path.read_text()), WorldSpec)
    except (tomllib.TOMLDecodeError, msgspec.ValidationError) as exc:
        raise WorldFileError(f"{path}: {exc}") from exc

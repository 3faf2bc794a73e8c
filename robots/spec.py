"""Robot descriptions as data: ``robots/<robot>/robot.toml`` loaded into typed specs."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated

import msgspec

ROBOTS_DIR = Path(__file__).resolve().parent


class RobotSpecError(Exception):
    """A robot description is missing or malformed."""


class UrdfSource(msgspec.Struct, forbid_unknown_fields=True):
    """Where the URDF comes from: a path inside example-robot-data's share folder."""

    source: str


class BasePose(msgspec.Struct, forbid_unknown_fields=True):
    """Pose of the URDF root link in the world: position [m] and roll-pitch-yaw [rad]."""

    xyz: list[float]
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


class ArmSpec(msgspec.Struct, forbid_unknown_fields=True):
    """The arm: joints, flange and tool links, waiting pose [rad] and limits."""

    joints: list[str]
    flange: str
    tool_link: str
    waiting_pose: list[float]
    velocity_limits: list[float]
    acceleration_limits: list[float]
    jerk_limits: list[float]
    ik_weights: list[float]
    motor_forces: list[float]
    posture_bias: float = 0.0

    def __post_init__(self) -> None:
        n = len(self.joints)
        for field in (
            "waiting_pose",
            "velocity_limits",
            "acceleration_limits",
            "jerk_limits",
            "ik_weights",
            "motor_forces",
        ):
            if len(getattr(self, field)) != n:
                raise ValueError(
                    f"arm.{field} has {len(getattr(self, field))} values, expected {n}"
                )


class BoxGeometry(msgspec.Struct, tag_field="type", tag="box", forbid_unknown_fields=True):
    """A box of ``size`` [x, y, z] m."""

    size: list[float]


class CylinderGeometry(
    msgspec.Struct, tag_field="type", tag="cylinder", forbid_unknown_fields=True
):
    """A cylinder along z: ``radius`` and ``length`` [m]."""

    radius: float
    length: float


class ExtraLink(msgspec.Struct, forbid_unknown_fields=True):
    """A link the derived URDF adds, fixed to ``parent`` at ``xyz`` [m] / ``rpy`` [rad]."""

    name: str
    parent: str
    xyz: list[float]
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    geometry: BoxGeometry | CylinderGeometry | None = None
    color: tuple[float, float, float, float] = (0.5, 0.5, 0.5, 1.0)
    mass: float = 0.0


class CollisionOverride(msgspec.Struct, forbid_unknown_fields=True):
    """Replaces every collision shape of URDF link ``link`` by ``geometry`` at ``xyz`` [m] /
    ``rpy`` [rad] in the link frame (visuals are kept). For shapes the physics engine handles
    poorly, e.g. a rounded finger pad that touches a box in one contact point."""

    link: str
    geometry: BoxGeometry | CylinderGeometry
    xyz: list[float]
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


class VacuumHardware(msgspec.Struct, tag_field="kind", tag="vacuum", forbid_unknown_fields=True):
    """A vacuum cup on ``link``: holds objects within ``attach_distance`` [m], ≤ capacity [kg]."""

    link: str
    attach_distance: float
    cup_radius: float
    capacity: float


class FingersHardware(msgspec.Struct, tag_field="kind", tag="fingers", forbid_unknown_fields=True):
    """Parallel-jaw fingers, per finger joint [m] = multiplier · gap [m] + offset [m].

    ``min_gap`` / ``max_gap`` [m] bound the gap between the finger pads; ``max_effort`` is the
    force limit per finger [N] (commands are clamped to it); ``holding_force`` [N] per finger is
    what the motor pushes with once the closing fingers have stopped on an object (at most the
    commanded force; ``None``: the commanded force); ``speed`` is the gap's closing and opening
    speed [m/s]; ``friction`` the fingers' lateral friction coefficient in simulation.
    """

    joints: list[str]
    multipliers: list[float]
    max_effort: float
    offsets: tuple[float, ...] = (0.0, 0.0)
    max_gap: float = 0.0
    min_gap: float = 0.0
    speed: float = 0.1
    friction: float = 1.0
    #: Torsional friction of the pads [m] (PyBullet's spinningFriction, multiplied by the held
    #: model's): a rounded pad touches a box in a small patch, so without it a held box turns
    #: about the closing axis when the arm accelerates. Rolling friction (0) would make the pads
    #: cling to the box when they open.
    spinning_friction: float = 0.1
    rolling_friction: float = 0.0
    holding_force: float | None = None

    def __post_init__(self) -> None:
        n = len(self.joints)
        if self.holding_force is not None and not 0.0 < self.holding_force <= self.max_effort:
            raise ValueError(
                f"fingers: expected 0 < holding_force <= max_effort ({self.max_effort} N), "
                f"got {self.holding_force}"
            )
        if len(self.multipliers) != n or len(self.offsets) != n:
            raise ValueError(f"fingers: {n} joints need {n} multipliers and {n} offsets")
        if any(m == 0.0 for m in self.multipliers):
            raise ValueError("fingers: multipliers must be non-zero")
        if not 0.0 <= self.min_gap < self.max_gap:
            raise ValueError(
                f"fingers: expected 0 <= min_gap < max_gap, got {self.min_gap}, {self.max_gap}"
            )


GripperHardware = Annotated[VacuumHardware | FingersHardware, msgspec.Meta(title="hardware")]


class StaticFrame(msgspec.Struct, forbid_unknown_fields=True):
    """A static frame: the pose of ``name`` in ``parent``; ``moving`` frames ride on the arm."""

    name: str
    parent: str
    xyz: list[float]
    quaternion: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    moving: bool = False


class RenderSpec(msgspec.Struct, forbid_unknown_fields=True):
    """Rendering hints: a colour for links the URDF leaves without material."""

    link_color: list[float] | None = None


class RobotSpec(msgspec.Struct, forbid_unknown_fields=True):
    """Everything robot-specific the generic services need."""

    name: str
    urdf: UrdfSource
    base: BasePose
    arm: ArmSpec
    gripper_hardware: GripperHardware
    description: str = ""
    extra_links: list[ExtraLink] = []
    collision_overrides: list[CollisionOverride] = []
    frames: list[StaticFrame] = []
    render: RenderSpec = msgspec.field(default_factory=RenderSpec)


def known_robots() -> list[str]:
    """Names of the robots that have a ``robot.toml``."""
    return sorted(p.parent.name for p in ROBOTS_DIR.glob("*/robot.toml"))


def load_robot(name: str) -> RobotSpec:
    """Load ``robots/<name>/robot.toml``; raise :class:`RobotSpecError` naming the known robots."""
    path = ROBOTS_DIR / name / "robot.toml"
    if not path.is_file():
        raise RobotSpecError(f"unknown robot {name!r}; known robots: {', '.join(known_robots())}")
    try:
        data = tomllib.loads(path.read_text())
        return msgspec.convert(data, RobotSpec)
    except (tomllib.TOMLDecodeError, msgspec.ValidationError) as exc:
        raise RobotSpecError(f"{path}: {exc}") from exc

"""The gripper and object catalogues: one TOML file per gripper or object, as typed structs.

Files live in ``robots/grippers/*.toml`` and ``robots/objects/*.toml`` (shipped as package data).
More catalogue *roots* — folders holding a ``grippers/`` and/or an ``objects/`` folder — come from
the environment variable ``GRABBER_CATALOGUE_PATH`` (``os.pathsep``-separated) and from the
``extra_roots`` argument of the loaders, in that order after the built-in one. Adding a gripper or
an object is adding a file; an ID or a name defined twice is an error naming both files.

Units: lengths [m], masses [kg]. IDs are plain integers. The file format is described in
``docs/catalogue.md``; the grasp knowledge built on it is in :mod:`services.manip_query`.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Annotated, Any, ClassVar, Generic, Literal, NamedTuple, Protocol, TypeVar

import msgspec

from schemas.codes import Strategy
from schemas.geometry import Pose

#: The built-in catalogue root (holds ``grippers/`` and ``objects/``).
BUILTIN_ROOT = Path(__file__).resolve().parent

#: Environment variable listing extra catalogue roots, separated by ``os.pathsep``.
CATALOGUE_PATH_ENV = "GRABBER_CATALOGUE_PATH"

#: Default distance [m] of the approach and depart poses from the grasp pose.
DEFAULT_APPROACH_DISTANCE = 0.1

Length = Annotated[float, msgspec.Meta(gt=0.0, le=100.0)]
NonNegativeLength = Annotated[float, msgspec.Meta(ge=0.0, le=100.0)]
Mass = Annotated[float, msgspec.Meta(gt=0.0)]
EntryId = Annotated[int, msgspec.Meta(ge=0, le=2**31 - 1)]
Name = Annotated[str, msgspec.Meta(min_length=1, pattern=r"^[A-Za-z0-9_]+$")]
GripperKind = Literal["parallel_jaw", "vacuum", "passive"]

GRASP_STRATEGIES = (Strategy.GRASP_FROM_ABOVE, Strategy.GRASP_FROM_SIDE)
APPROACH_STRATEGIES = (Strategy.APPROACH_Z_TOOL, Strategy.APPROACH_LATERAL_SLIDE)
DEPART_STRATEGIES = (Strategy.DEPART_Z_TOOL, Strategy.DEPART_LATERAL_SLIDE)

#: Symmetry folds allowed about an axis (0 = any angle, a solid of revolution).
SYMMETRY_FOLDS = (0, 2, 3, 4, 6)


class CatalogueError(Exception):
    """A catalogue file or folder is missing, malformed, or clashes with another one."""


# --- grippers -----------------------------------------------------------------------------------


class ParallelJawGripper(
    msgspec.Struct,
    tag_field="kind",
    tag="parallel_jaw",
    forbid_unknown_fields=True,
    frozen=True,
    kw_only=True,
):
    """Two fingers closing along the generic gripper frame's y axis, meeting at its origin.

    ``min_opening`` / ``max_opening``: the gap between the finger pads fully closed / open [m];
    an object is held when its width across the fingers lies strictly above the first and at most
    the second. ``finger_depth``: how far an object may reach between the fingers from the gripper
    frame back toward the palm (along −z) [m]. ``capacity``: heaviest object it may lift [kg].
    """

    kind: ClassVar[GripperKind] = "parallel_jaw"
    id: EntryId
    name: Name
    min_opening: NonNegativeLength
    max_opening: Length
    finger_depth: Length
    capacity: Mass = math.inf
    description: str = ""

    def __post_init__(self) -> None:
        if self.min_opening >= self.max_opening:
            raise ValueError(
                f"min_opening {self.min_opening} m must be below max_opening {self.max_opening} m"
            )


class VacuumGripper(
    msgspec.Struct,
    tag_field="kind",
    tag="vacuum",
    forbid_unknown_fields=True,
    frozen=True,
    kw_only=True,
):
    """A suction cup whose face is the generic gripper frame's origin, pushing along +z.

    ``cup_radius`` [m]; ``capacity``: heaviest object it may lift [kg]; ``needs_seal``: true when
    the face it holds must cover the whole cup (a real cup); false when contact at the face centre
    is enough (a virtual vacuum, whose cup may overhang a narrow face).
    """

    kind: ClassVar[GripperKind] = "vacuum"
    id: EntryId
    name: Name
    cup_radius: Length
    capacity: Mass
    needs_seal: bool
    description: str = ""


class PassiveTool(
    msgspec.Struct,
    tag_field="kind",
    tag="passive",
    forbid_unknown_fields=True,
    frozen=True,
    kw_only=True,
):
    """A tool that cannot hold anything (e.g. a pusher): no grasp strategy for any object."""

    kind: ClassVar[GripperKind] = "passive"
    id: EntryId
    name: Name
    description: str = ""


GripperSpec = ParallelJawGripper | VacuumGripper | PassiveTool


# --- objects ------------------------------------------------------------------------------------


class BoxShape(
    msgspec.Struct, tag_field="type", tag="box", forbid_unknown_fields=True, frozen=True
):
    """A box of ``size`` [x, y, z] m along the object's own axes, centred on its origin."""

    size: tuple[Length, Length, Length]


class CylinderShape(
    msgspec.Struct, tag_field="type", tag="cylinder", forbid_unknown_fields=True, frozen=True
):
    """A cylinder along the object's z, centred on its origin: ``diameter`` and ``height`` [m]."""

    diameter: Length
    height: Length

    @property
    def radius(self) -> float:
        """Half the diameter [m]."""
        return self.diameter / 2.0


Shape = BoxShape | CylinderShape


class Symmetry(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """The object looks the same after turning 360°/``fold`` about its own ``axis`` (0: any angle).

    Axes pass through the object's origin.
    """

    axis: Literal["x", "y", "z"]
    fold: int

    def __post_init__(self) -> None:
        if self.fold not in SYMMETRY_FOLDS:
            raise ValueError(f"symmetry fold {self.fold} is not one of {SYMMETRY_FOLDS}")


class GraspOverride(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """Explicit grasp poses for one strategy, for the grippers named by ID or kind.

    ``grasp_poses`` are object-in-gripper poses (T_grip_obj), default first; an empty list removes
    the strategy. The approach and depart poses follow from the listed strategies (default first).
    The gripper's capacity still applies; the geometric checks do not.
    """

    gripper_ids: list[EntryId] = []
    gripper_kinds: list[GripperKind] = []
    grasp_strategy: Strategy
    grasp_poses: list[Pose]
    approach_strategies: list[Strategy] = msgspec.field(
        default_factory=lambda: [Strategy.APPROACH_Z_TOOL]
    )
    depart_strategies: list[Strategy] = msgspec.field(
        default_factory=lambda: [Strategy.DEPART_Z_TOOL]
    )

    def __post_init__(self) -> None:
        if not self.gripper_ids and not self.gripper_kinds:
            raise ValueError("an override names no gripper: give gripper_ids or gripper_kinds")
        _check_codes("grasp_strategy", [self.grasp_strategy], GRASP_STRATEGIES)
        _check_codes("approach_strategies", self.approach_strategies, APPROACH_STRATEGIES)
        _check_codes("depart_strategies", self.depart_strategies, DEPART_STRATEGIES)
        if self.grasp_poses and not (self.approach_strategies and self.depart_strategies):
            raise ValueError("an override with grasp poses needs approach and depart strategies")

    def applies_to(self, gripper: GripperSpec) -> bool:
        """Whether this override is meant for ``gripper``."""
        return gripper.id in self.gripper_ids or gripper.kind in self.gripper_kinds


class ObjectSpec(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """An object: shape and size [m] about its origin, mass [kg] and symmetries.

    ``symmetries`` left out means those of the bare shape (a box: half turns about x, y and z; a
    cylinder: any angle about z and a half turn about x). ``approach_distance`` [m]: the least
    distance of the approach and depart poses from the grasp pose. ``overrides`` replace the
    computed options of a strategy for some grippers.
    """

    id: EntryId
    name: Name
    mass: Mass
    shape: Shape
    description: str = ""
    symmetries: list[Symmetry] | None = None
    approach_distance: Length = DEFAULT_APPROACH_DISTANCE
    overrides: list[GraspOverride] = []

    def __post_init__(self) -> None:
        if self.symmetries is not None:
            _check_symmetries(self.symmetries)

    def effective_symmetries(self) -> list[Symmetry]:
        """The declared symmetries, or the bare shape's when none are declared."""
        if self.symmetries is not None:
            return list(self.symmetries)
        if isinstance(self.shape, BoxShape):
            return [Symmetry("z", 2), Symmetry("x", 2), Symmetry("y", 2)]
        return [Symmetry("z", 0), Symmetry("x", 2)]

    @property
    def top(self) -> float:
        """Height of the top face (the +z face) above the origin [m]."""
        if isinstance(self.shape, BoxShape):
            return self.shape.size[2] / 2.0
        return self.shape.height / 2.0


def _check_codes(field: str, codes: list[Strategy], allowed: tuple[Strategy, ...]) -> None:
    for code in codes:
        if code not in allowed:
            names = ", ".join(f"{s.value} {s.name}" for s in allowed)
            raise ValueError(f"{field}: {code.value} {code.name} is not one of {names}")
    if len(set(codes)) != len(codes):
        raise ValueError(f"{field} lists a strategy twice")


def _check_symmetries(symmetries: list[Symmetry]) -> None:
    """Refuse symmetry sets that do not form a finite group (times at most one round axis)."""
    axes = [s.axis for s in symmetries]
    if len(set(axes)) != len(axes):
        raise ValueError("symmetries name an axis twice")
    special = [s for s in symmetries if s.fold not in (2, 4)]
    if len(special) > 1 or (special and any(s.fold != 2 for s in symmetries if s not in special)):
        raise ValueError(
            "symmetries: at most one axis may have a fold other than 2 or 4, and then the other "
            "axes must have fold 2 (anything else is not a finite set of turns)"
        )


# --- catalogues ---------------------------------------------------------------------------------


class _Entry(Protocol):
    @property
    def id(self) -> int: ...

    @property
    def name(self) -> str: ...


EntryT = TypeVar("EntryT", bound=_Entry)


class Catalogue(Mapping[int, EntryT], Generic[EntryT]):
    """Entries by ID, each with the file it came from; ``kind`` is ``"gripper"`` or ``"object"``."""

    def __init__(self, kind: str, entries: Mapping[int, EntryT], sources: Mapping[int, Path]):
        self.kind = kind
        self._entries = dict(sorted(entries.items()))
        self._sources = dict(sources)

    def __getitem__(self, entry_id: int) -> EntryT:
        return self._entries[entry_id]

    def __iter__(self) -> Iterator[int]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def by_name(self, name: str) -> EntryT | None:
        """The entry called ``name`` (case-insensitive), or None: its catalogue name
        (``TOY_BLOCK_ID``) or its file's stem, which is the name the simulator's models use
        (``toy_block``)."""
        wanted = name.lower()
        for entry_id, entry in self._entries.items():
            stem = self._sources[entry_id].stem.lower() if entry_id in self._sources else ""
            if wanted in (entry.name.lower(), stem):
                return entry
        return None

    def source(self, entry_id: int) -> Path:
        """The file entry ``entry_id`` was loaded from."""
        return self._sources[entry_id]

    def known(self) -> str:
        """The known entries as ``"1000 TOY_BLOCK_ID (toy_block), 1001 …"``."""
        return (
            ", ".join(
                f"{e.id} {e.name}" + (f" ({self._sources[i].stem})" if i in self._sources else "")
                for i, e in self._entries.items()
            )
            or "none"
        )


class Catalogues(NamedTuple):
    """Both catalogues."""

    grippers: Catalogue[GripperSpec]
    objects: Catalogue[ObjectSpec]


def catalogue_roots(extra_roots: Iterable[str | os.PathLike[str]] = ()) -> list[Path]:
    """The catalogue roots: the built-in one, then ``GRABBER_CATALOGUE_PATH``, then ``extra_roots``.

    Raises :class:`CatalogueError` for a root that is not a folder with ``grippers/`` or
    ``objects/`` in it.
    """
    env = os.environ.get(CATALOGUE_PATH_ENV, "")
    roots = [BUILTIN_ROOT]
    roots += [Path(p) for p in env.split(os.pathsep) if p.strip()]
    roots += [Path(p) for p in extra_roots]
    for root in roots[1:]:
        if not (root / "grippers").is_dir() and not (root / "objects").is_dir():
            raise CatalogueError(
                f"catalogue root {root} has neither a grippers/ nor an objects/ folder "
                f"(roots come from {CATALOGUE_PATH_ENV} and the loader's extra_roots)"
            )
    return roots


def load_gripper_catalogue(
    extra_roots: Iterable[str | os.PathLike[str]] = (),
) -> Catalogue[GripperSpec]:
    """Load every ``grippers/*.toml`` under the catalogue roots (see :func:`catalogue_roots`)."""
    return _load("gripper", "grippers", GripperSpec, catalogue_roots(extra_roots))


def load_object_catalogue(
    extra_roots: Iterable[str | os.PathLike[str]] = (),
) -> Catalogue[ObjectSpec]:
    """Load every ``objects/*.toml`` under the catalogue roots (see :func:`catalogue_roots`)."""
    return _load("object", "objects", ObjectSpec, catalogue_roots(extra_roots))


def load_catalogues(extra_roots: Iterable[str | os.PathLike[str]] = ()) -> Catalogues:
    """Load both catalogues from the same roots."""
    roots = list(extra_roots)
    return Catalogues(load_gripper_catalogue(roots), load_object_catalogue(roots))


def _load(kind: str, folder: str, spec_type: Any, roots: list[Path]) -> Catalogue[Any]:
    entries: dict[int, Any] = {}
    sources: dict[int, Path] = {}
    names: dict[str, Path] = {}
    for root in roots:
        directory = root / folder
        if not directory.is_dir():
            continue
        for path in sorted(directory.glob("*.toml")):
            entry = _load_file(path, spec_type)
            if entry.id in entries:
                raise CatalogueError(
                    f"{path}: {kind} id {entry.id} is already defined in {sources[entry.id]}"
                )
            if entry.name.lower() in names:
                raise CatalogueError(
                    f"{path}: {kind} name {entry.name} is already defined in "
                    f"{names[entry.name.lower()]}"
                )
            entries[entry.id] = entry
            sources[entry.id] = path
            names[entry.name.lower()] = path
    return Catalogue(kind, entries, sources)


def _load_file(path: Path, spec_type: Any) -> Any:
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
        entry = msgspec.convert(data, spec_type)
    except (OSError, tomllib.TOMLDecodeError, msgspec.ValidationError) as exc:
        raise CatalogueError(f"{path}: {exc}") from exc
    return entry

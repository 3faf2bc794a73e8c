"""object_finder's tuning as data: ``services/object_finder/finder.toml`` loaded into structs."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated

import msgspec

from services.object_finder.errors import FinderConfigError

#: The built-in tuning file.
DEFAULT_CONFIG = Path(str(resources.files("services.object_finder"))) / "finder.toml"

Length = Annotated[float, msgspec.Meta(gt=0.0, le=10.0)]
Fraction = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
Count = Annotated[int, msgspec.Meta(ge=1, le=10**7)]


class SurfaceConfig(msgspec.Struct, forbid_unknown_fields=True):
    """Support-surface search (see finder.toml)."""

    min_height: Length
    bin: Length
    inlier: Length
    min_points: Count
    max_tilt: Annotated[float, msgspec.Meta(ge=0.0, le=45.0)]
    keep_tolerance: Fraction


class SegmentConfig(msgspec.Struct, forbid_unknown_fields=True):
    """What counts as resting on the surface, and the grid cell [m]."""

    min_height: Length
    max_height: Length
    cell: Length
    min_cluster_points: Count


class MatchConfig(msgspec.Struct, forbid_unknown_fields=True):
    """Template search of the catalogue objects' top faces."""

    layer: Length
    yaw_step: Annotated[float, msgspec.Meta(gt=0.0, le=90.0)]
    coarse_yaw_step: Annotated[float, msgspec.Meta(gt=0.0, le=90.0)]
    refine_best: Count
    min_coverage: Fraction
    min_area: Fraction
    border: Length
    free_weight: Annotated[float, msgspec.Meta(ge=0.0, le=10.0)]
    border_weight: Annotated[float, msgspec.Meta(ge=0.0, le=10.0)]
    see_through: Fraction
    max_objects: Count


class RefineConfig(msgspec.Struct, forbid_unknown_fields=True):
    """Least-squares fit of each match to its model."""

    margin: Length
    loss_scale: Length
    max_fit_error: Length
    max_shift: Length
    max_turn: Annotated[float, msgspec.Meta(gt=0.0, le=90.0)]


class SelfFilterConfig(msgspec.Struct, forbid_unknown_fields=True):
    """The robot self-filter: its links' shapes grown by ``margin``, at the joint state nearest
    the image (of the newest ``history`` joint_states)."""

    margin: Length
    history: Count


class FinderConfig(msgspec.Struct, forbid_unknown_fields=True):
    """The whole tuning file."""

    surface: SurfaceConfig
    segment: SegmentConfig
    match: MatchConfig
    refine: RefineConfig
    self_filter: SelfFilterConfig


def load_config(path: Path = DEFAULT_CONFIG) -> FinderConfig:
    """Load the tuning file; :class:`FinderConfigError` naming the file and the problem."""
    try:
        return msgspec.convert(tomllib.loads(path.read_text()), FinderConfig)
    except (OSError, tomllib.TOMLDecodeError, msgspec.ValidationError) as exc:
        raise FinderConfigError(f"{path}: {exc}") from exc

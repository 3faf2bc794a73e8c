"""manip_query's knowledge: answer a :class:`ManipQueryRequest` from the catalogues.

Replies hold key poses of the **object frame relative to the generic gripper frame**
(``X_grip_obj``). For an object pose ``X_ref_obj`` the gripper goes to
``X_ref_grip = X_ref_obj · inv(X_grip_obj)``
(:func:`objectgrabber.transforms.gripper_target`).
Picking applies the approach, grasp and depart poses to the object's current pose; **placing
applies the same three relative poses to the desired object pose** (approach above the drop-off,
place, depart), with the option index used for the grasp (or one of
:func:`services.manip_query.symmetry.placement_equivalents`).

Query codes (docs/interfaces.md, "Codes"), options default first and distinct:

- ``TEST_PING``: ``valid_reply`` true, empty lists; IDs are not checked.
- ``GRASP_STRATEGY_OPTIONS_QUERY``: the grasp strategies.
- ``APPROACH_`` / ``DEPART_STRATEGY_OPTIONS_QUERY``: the approach / depart strategies of the grasp
  strategy ``grasp_option`` (−1: the first one).
- ``GET_GRASP_POSE_TRANSFORMS`` / ``GET_APPROACH_POSE_TRANSFORMS`` / ``GET_DEPART_POSE_TRANSFORMS``:
  the pose options of that grasp strategy, with ``approach_option`` / ``depart_option`` (−1: the
  first available); approach pose *i* and depart pose *i* belong to grasp pose *i*.

An unknown gripper or object raises :class:`UnknownGripperError` / :class:`UnknownObjectError`; an
unknown query code or an option that is no strategy of this pair raises
:class:`InvalidRequestError`. A pair with no grasp at all (a passive tool, an object over capacity)
answers ``valid_reply: false`` with empty lists.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Mapping, Sequence

from objectgrabber import transforms as tf
from objectgrabber.transforms import Matrix
from robots.catalogue import (
    APPROACH_STRATEGIES,
    DEPART_STRATEGIES,
    GRASP_STRATEGIES,
    Catalogues,
    load_catalogues,
)
from schemas.codes import QueryCode, Strategy
from schemas.manip_query import ManipQueryReply, ManipQueryRequest
from services.manip_query.errors import (
    InvalidRequestError,
    UnknownGripperError,
    UnknownObjectError,
)
from services.manip_query.strategies import GraspFamily, grasp_families

#: The "first available" option value.
FIRST_AVAILABLE = -1


@functools.cache
def default_catalogues() -> Catalogues:
    """The catalogues from the built-in roots and ``GRABBER_CATALOGUE_PATH``, loaded once."""
    return load_catalogues()


def answer(request: ManipQueryRequest, catalogues: Catalogues | None = None) -> ManipQueryReply:
    """Answer one manip_query request (see the module docstring); ``catalogues`` default to
    :func:`default_catalogues`. Raises a :class:`ManipQueryError` subclass for bad input."""
    code = _query_code(request.query_code)
    if code is QueryCode.TEST_PING:
        return ManipQueryReply(valid_reply=True)
    families = families_for(request.gripper_id, request.object_id, catalogues)
    if code is QueryCode.GRASP_STRATEGY_OPTIONS_QUERY:
        return _reply_strategies([f.strategy for f in families])
    option = _checked(request.grasp_option, GRASP_STRATEGIES, "grasp_option")
    approach = depart = None
    if code is QueryCode.GET_APPROACH_POSE_TRANSFORMS:
        approach = _checked(request.approach_option, APPROACH_STRATEGIES, "approach_option")
    if code is QueryCode.GET_DEPART_POSE_TRANSFORMS:
        depart = _checked(request.depart_option, DEPART_STRATEGIES, "depart_option")
    if not families:
        return ManipQueryReply(valid_reply=False)
    family = _choose_family(families, option)
    if code is QueryCode.APPROACH_STRATEGY_OPTIONS_QUERY:
        return _reply_strategies(list(family.approaches))
    if code is QueryCode.DEPART_STRATEGY_OPTIONS_QUERY:
        return _reply_strategies(list(family.departs))
    if code is QueryCode.GET_GRASP_POSE_TRANSFORMS:
        return _reply_poses(family.grasps)
    if code is QueryCode.GET_APPROACH_POSE_TRANSFORMS:
        return _reply_poses(_choose(family.approaches, approach, "approach", family))
    return _reply_poses(_choose(family.departs, depart, "depart", family))


def families_for(
    gripper_id: int, object_id: int, catalogues: Catalogues | None = None
) -> tuple[GraspFamily, ...]:
    """The grasp families of a (gripper, object) pair, checking both IDs against the catalogues.

    With the default catalogues (which never change once loaded) the result is cached.
    """
    if catalogues is None:
        return _default_families(gripper_id, object_id)
    gripper = catalogues.grippers.get(gripper_id)
    if gripper is None:
        raise UnknownGripperError(gripper_id, catalogues.grippers.known())
    obj = catalogues.objects.get(object_id)
    if obj is None:
        raise UnknownObjectError(object_id, catalogues.objects.known())
    return tuple(grasp_families(gripper, obj))


@functools.cache
def _default_families(gripper_id: int, object_id: int) -> tuple[GraspFamily, ...]:
    return families_for(gripper_id, object_id, default_catalogues())


def _query_code(value: int) -> QueryCode:
    try:
        return QueryCode(value)
    except ValueError as exc:
        known = ", ".join(f"{c.value} {c.name}" for c in QueryCode)
        raise InvalidRequestError(f"unknown query_code {value}; expected one of {known}") from exc


def _checked(value: int, allowed: Sequence[Strategy], field: str) -> Strategy | None:
    """The strategy ``value`` names (None for "first available"), if it is of the right kind."""
    if value == FIRST_AVAILABLE:
        return None
    if value not in [s.value for s in allowed]:
        names = ", ".join(f"{s.value} {s.name}" for s in allowed)
        raise InvalidRequestError(
            f"{field} {value} is not one of {names}, or {FIRST_AVAILABLE} for the first available"
        )
    return Strategy(value)


def _choose_family(families: Sequence[GraspFamily], option: Strategy | None) -> GraspFamily:
    if option is None:
        return families[0]
    for family in families:
        if family.strategy is option:
            return family
    raise InvalidRequestError(
        f"grasp_option {option.value} {option.name} is not a grasp strategy of this gripper and "
        f"object; available: {_names(f.strategy for f in families)}"
    )


def _choose(
    options: Mapping[Strategy, tuple[Matrix, ...]],
    option: Strategy | None,
    kind: str,
    family: GraspFamily,
) -> tuple[Matrix, ...]:
    if option is None:
        return next(iter(options.values()))
    if option not in options:
        raise InvalidRequestError(
            f"{kind}_option {option.value} {option.name} is not a {kind} strategy of "
            f"{family.strategy.name} for this gripper and object; available: {_names(options)}"
        )
    return options[option]


def _names(strategies: Iterable[Strategy]) -> str:
    return ", ".join(f"{s.value} {s.name}" for s in strategies)


def _reply_strategies(strategies: list[Strategy]) -> ManipQueryReply:
    return ManipQueryReply(
        valid_reply=bool(strategies), grasp_strategy_options=[int(s) for s in strategies]
    )


def _reply_poses(poses: Sequence[Matrix]) -> ManipQueryReply:
    return ManipQueryReply(
        valid_reply=bool(poses),
        gripper_pose_options=[tf.to_pose(p, canonical=True) for p in poses],
    )

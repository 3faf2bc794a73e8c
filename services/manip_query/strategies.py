"""Grasp strategies computed from gripper and object geometry, plus the objects' explicit overrides.

Frames. The object frame is its catalogue file's (box and cylinder centred on the origin, z "up":
*from above* means from the object's +z side, whatever the object's pose in the world). The generic
gripper frame has its origin between the fingertips (parallel jaw) or on the cup face (vacuum), z
pointing out of the gripper toward the object, and y along the fingers' closing axis.

Rules (lengths [m], masses [kg]); every option keeps the object within the gripper's capacity:

- parallel jaw, box: ``GRASP_FROM_ABOVE``, gripper z along the object's −z, the fingers straddling
  a horizontal side whose width fits the opening (narrower side first, the object's y before x when
  equal), each followed by its twin turned 180° about the gripper z. The grasp point is the origin,
  or lower than the top by ``finger_depth`` when the object is taller than twice that.
- parallel jaw, upright cylinder whose diameter fits: ``GRASP_FROM_ABOVE`` at four yaws, and
  ``GRASP_FROM_SIDE`` with the gripper z radial toward the axis at four polar angles, the fingers
  horizontal, gripper x down then up; approached along the tool z or by a lateral slide down the
  object's z, departed by lifting along the object's z (default) or backing out along the tool z.
- vacuum, box or cylinder: ``GRASP_FROM_ABOVE`` on the top face centre at four yaws (0°, 180°, 90°,
  270° about the face normal; 0° and 180° are a box's twins). A cup that needs a seal needs a top
  face covering the whole cup; one that does not (a virtual vacuum) only touches the face centre.
- passive tools: nothing.

Approach and depart poses are the grasp pose moved back along the gripper −z (``*_Z_TOOL``) or
along the object's +z (``*_LATERAL_SLIDE``) by the object's ``approach_distance`` (0.1 m by
default), or farther when needed for the gripper frame to clear the object by
:data:`APPROACH_CLEARANCE`. A depart pose, like the others, is relative to the object's pose *at the
grasp*: when picking, the object moves along with the gripper; when placing, it stays.

Placing uses the same three relative poses applied to the desired object pose.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from objectgrabber import transforms as tf
from objectgrabber.transforms import Matrix
from robots.catalogue import (
    BoxShape,
    CylinderShape,
    GripperSpec,
    ObjectSpec,
    ParallelJawGripper,
    PassiveTool,
    Shape,
    VacuumGripper,
)
from schemas.codes import Strategy

#: Least gap [m] between the gripper frame at an approach or depart pose and the object.
APPROACH_CLEARANCE = 0.02

#: Yaws [deg] about the object's z of grasps from above, in order of preference.
TOP_YAWS_DEG = (0.0, 180.0, 90.0, 270.0)

#: Polar angles [deg] about the object's z of side grasps, in order of preference.
SIDE_POLAR_ANGLES_DEG = (0.0, 180.0, 90.0, 270.0)

_Z_TOOL = (Strategy.APPROACH_Z_TOOL, Strategy.DEPART_Z_TOOL)
_UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class GraspFamily:
    """The options of one grasp strategy, as object-in-gripper transforms ``T_grip_obj``.

    ``grasps[i]``, ``approaches[s][i]`` and ``departs[s][i]`` belong together; the mappings hold
    the approach and depart strategies in order of preference.
    """

    strategy: Strategy
    grasps: tuple[Matrix, ...]
    approaches: Mapping[Strategy, tuple[Matrix, ...]] = field(default_factory=dict)
    departs: Mapping[Strategy, tuple[Matrix, ...]] = field(default_factory=dict)


@dataclass(frozen=True)
class _Plan:
    """One strategy as gripper-in-object transforms (``T_obj_grip``), before the key poses."""

    strategy: Strategy
    grippers: list[Matrix]
    approaches: list[Strategy]
    departs: list[Strategy]


def grasp_families(gripper: GripperSpec, obj: ObjectSpec) -> list[GraspFamily]:
    """Every grasp strategy of ``gripper`` on ``obj``, preferred first; empty when there is none."""
    if isinstance(gripper, PassiveTool) or obj.mass > gripper.capacity:
        return []
    if isinstance(gripper, ParallelJawGripper):
        plans = _parallel_jaw_plans(gripper, obj)
    else:
        plans = _vacuum_plans(gripper, obj)
    plans = _apply_overrides(plans, gripper, obj)
    return [_family(plan, obj) for plan in plans]


def _parallel_jaw_plans(gripper: ParallelJawGripper, obj: ObjectSpec) -> list[_Plan]:
    def fits(width: float) -> bool:
        return gripper.min_opening < width <= gripper.max_opening

    grasp_height = max(0.0, obj.top - gripper.finger_depth)
    plans: list[_Plan] = []
    above: list[Matrix] = []
    shape = obj.shape
    if isinstance(shape, BoxShape):
        sides = sorted(
            [(shape.size[1], TOP_YAWS_DEG[:2]), (shape.size[0], TOP_YAWS_DEG[2:])],
            key=lambda side: side[0],
        )
        for width, yaws in sides:
            if fits(width):
                above += [_from_above(grasp_height, yaw) for yaw in yaws]
    elif fits(shape.diameter):
        above = [_from_above(grasp_height, yaw) for yaw in TOP_YAWS_DEG]
    if above:
        plans.append(_Plan(Strategy.GRASP_FROM_ABOVE, above, [_Z_TOOL[0]], [_Z_TOOL[1]]))
    if (
        isinstance(shape, CylinderShape)
        and fits(shape.diameter)
        and shape.radius <= gripper.finger_depth
    ):
        plans.append(
            _Plan(
                Strategy.GRASP_FROM_SIDE,
                _from_side(),
                [Strategy.APPROACH_Z_TOOL, Strategy.APPROACH_LATERAL_SLIDE],
                [Strategy.DEPART_LATERAL_SLIDE, Strategy.DEPART_Z_TOOL],
            )
        )
    return plans


def _vacuum_plans(gripper: VacuumGripper, obj: ObjectSpec) -> list[_Plan]:
    shape = obj.shape
    if isinstance(shape, BoxShape):
        face_radius = min(shape.size[0], shape.size[1]) / 2.0  # the largest circle in the face
    else:
        face_radius = shape.radius
    if gripper.needs_seal and face_radius < gripper.cup_radius:
        return []
    top = [_from_above(obj.top, yaw) for yaw in TOP_YAWS_DEG]
    return [_Plan(Strategy.GRASP_FROM_ABOVE, top, [_Z_TOOL[0]], [_Z_TOOL[1]])]


def _from_above(height: float, yaw_deg: float) -> Matrix:
    """Gripper on the object's z axis at ``height`` [m], z down, turned by ``yaw_deg`` about z.

    At yaw 0 the gripper x is along the object's −x and its y along the object's y.
    """
    base = tf.from_axes((0.0, 0.0, height), z_axis=(0.0, 0.0, -1.0), y_axis=(0.0, 1.0, 0.0))
    return tf.rotation_z(math.radians(yaw_deg)) @ base


def _from_side() -> list[Matrix]:
    """Gripper origin on the cylinder's axis at mid-height, z radial inward, fingers horizontal."""
    grippers = []
    for polar in SIDE_POLAR_ANGLES_DEG:
        angle = math.radians(polar)
        z_axis = -np.array([math.cos(angle), math.sin(angle), 0.0])
        for x_axis in (-_UP, _UP):
            frame = tf.from_axes((0.0, 0.0, 0.0), z_axis, np.cross(z_axis, x_axis))
            grippers.append(frame)
    return grippers


def _apply_overrides(plans: list[_Plan], gripper: GripperSpec, obj: ObjectSpec) -> list[_Plan]:
    """Replace (or add, or with no poses remove) the strategies the object's overrides name."""
    result = list(plans)
    for override in obj.overrides:
        if not override.applies_to(gripper):
            continue
        index = next(
            (i for i, p in enumerate(result) if p.strategy == override.grasp_strategy), None
        )
        if not override.grasp_poses:
            if index is not None:
                del result[index]
            continue
        plan = _Plan(
            override.grasp_strategy,
            [tf.inverse(tf.from_pose(p)) for p in override.grasp_poses],
            list(override.approach_strategies),
            list(override.depart_strategies),
        )
        if index is None:
            result.append(plan)
        else:
            result[index] = plan
    return result


def _family(plan: _Plan, obj: ObjectSpec) -> GraspFamily:
    return GraspFamily(
        strategy=plan.strategy,
        grasps=tuple(tf.inverse(g) for g in plan.grippers),
        approaches=MappingProxyType({s: _moved(plan.grippers, s, obj) for s in plan.approaches}),
        departs=MappingProxyType({s: _moved(plan.grippers, s, obj) for s in plan.departs}),
    )


def _moved(grippers: Sequence[Matrix], strategy: Strategy, obj: ObjectSpec) -> tuple[Matrix, ...]:
    """The approach or depart ``T_grip_obj`` of each grasp for ``strategy``."""
    moved = []
    for grip in grippers:
        origin = grip[:3, 3]
        direction = -grip[:3, 2] if strategy in _Z_TOOL else _UP
        distance = max(
            obj.approach_distance, _reach(obj.shape, origin, direction) + APPROACH_CLEARANCE
        )
        moved.append(tf.inverse(tf.translation(*(distance * direction)) @ grip))
    return tuple(moved)


def _reach(shape: Shape, origin: np.ndarray, direction: np.ndarray) -> float:
    """How far [m] the object reaches beyond ``origin`` along the unit ``direction``."""
    if isinstance(shape, BoxShape):
        extent = float(np.abs(direction) @ (np.asarray(shape.size) / 2.0))
    else:
        extent = (
            shape.radius * math.hypot(direction[0], direction[1])
            + abs(direction[2]) * shape.height / 2.0
        )
    return extent - float(direction @ origin)

"""manip_query's knowledge core: catalogues, strategies, key poses, placing and bad input.

The physical checks here are written independently of the implementation: they apply each
returned ``T_grip_obj`` to an object pose (``T_ref_grip = T_ref_obj · inv(T_grip_obj)``) and check
in the world where the gripper ends up. The parallel-jaw fingers close along the gripper's y axis.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import RigidTransform, Rotation

from objectgrabber import example_task
from objectgrabber import transforms as tf
from robots.catalogue import (
    BUILTIN_ROOT,
    CATALOGUE_PATH_ENV,
    BoxShape,
    CatalogueError,
    Catalogues,
    GripperSpec,
    ObjectSpec,
    ParallelJawGripper,
    PassiveTool,
    VacuumGripper,
    load_catalogues,
    load_gripper_catalogue,
    load_object_catalogue,
)
from robots.spec import FingersHardware, load_robot
from schemas.codes import ErrorCode, GripperId, ObjectId, QueryCode, Strategy
from schemas.geometry import Point, Pose, Quaternion
from schemas.manip_query import ManipQueryReply, ManipQueryRequest
from services.manip_query import (
    InvalidRequestError,
    ManipQueryError,
    UnknownGripperError,
    UnknownObjectError,
    answer,
)
from services.manip_query.symmetry import placement_equivalents

CATS = load_catalogues()


def gripper_pose(object_pose: Pose, grip_obj: Pose) -> Pose:
    """Where the gripper goes to hold an object held at ``grip_obj`` at ``object_pose``."""
    return tf.to_pose(tf.gripper_target(tf.from_pose(object_pose), tf.from_pose(grip_obj)))


TOL = 1e-9
APPROACH_CODES = {Strategy.APPROACH_Z_TOOL, Strategy.APPROACH_LATERAL_SLIDE}
Z_TOOL = {Strategy.APPROACH_Z_TOOL, Strategy.DEPART_Z_TOOL}

NEW_BOX = """
id = 2000
name = "NEW_BOX"
mass = 0.3
[shape]
type = "box"
size = [0.06, 0.04, 0.08]
"""
NEW_CYLINDER = """
id = 2001
name = "NEW_CYLINDER"
mass = 0.2
[shape]
type = "cylinder"
diameter = 0.04
height = 0.15
"""
WIDE_JAW = """
id = 20
name = "WIDE_JAW"
kind = "parallel_jaw"
min_opening = 0.0
max_opening = 0.085
finger_depth = 0.04
"""


# --- helpers ------------------------------------------------------------------------------------


def ask(
    gripper: int,
    obj: int,
    code: int,
    grasp: int = 0,
    approach: int = -1,
    depart: int = -1,
    cats: Catalogues | None = None,
) -> ManipQueryReply:
    request = ManipQueryRequest(
        object_id=obj,
        gripper_id=gripper,
        query_code=code,
        grasp_option=grasp,
        approach_option=approach,
        depart_option=depart,
    )
    return answer(request, cats if cats is not None else CATS)


def to_transform(pose: Pose) -> RigidTransform:
    return RigidTransform.from_components(
        pose.position.as_list(), Rotation.from_quat(pose.orientation.as_list())
    )


def numbers(reply: ManipQueryReply) -> list[tuple[tuple[float, ...], tuple[float, ...]]]:
    return [
        (tuple(p.position.as_list()), tuple(p.orientation.as_list()))
        for p in reply.gripper_pose_options
    ]


def shape_points(obj: ObjectSpec) -> np.ndarray:
    """Points whose convex hull is the object (box corners; cylinder rims, finely sampled)."""
    shape = obj.shape
    if isinstance(shape, BoxShape):
        half = np.asarray(shape.size) / 2.0
        return np.array(list(itertools.product(*[(-h, h) for h in half])))
    angles = np.linspace(0.0, 2.0 * np.pi, 3600, endpoint=False)
    rim = np.column_stack([shape.radius * np.cos(angles), shape.radius * np.sin(angles)])
    top = np.column_stack([rim, np.full(len(rim), shape.height / 2.0)])
    return np.vstack([top, top * [1.0, 1.0, -1.0]])


def reach(obj: ObjectSpec, point: np.ndarray, direction: np.ndarray) -> float:
    """How far the object reaches beyond ``point`` along ``direction`` (object frame) [m]."""
    return float(np.max((shape_points(obj) - point) @ direction))


def inside(obj: ObjectSpec, point: np.ndarray, margin: float = 1e-9) -> bool:
    shape = obj.shape
    if isinstance(shape, BoxShape):
        return bool(np.all(np.abs(point) <= np.asarray(shape.size) / 2.0 + margin))
    return bool(
        math.hypot(point[0], point[1]) <= shape.radius + margin
        and abs(point[2]) <= shape.height / 2.0 + margin
    )


def parallel(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.linalg.norm(np.cross(a, b)) < 1e-9 and np.dot(a, b) > 0.0)


def check_unit_and_distinct(reply: ManipQueryReply) -> None:
    transforms = []
    for pose in reply.gripper_pose_options:
        assert abs(np.linalg.norm(pose.orientation.as_list()) - 1.0) < 1e-12
        transforms.append(to_transform(pose))
    for a, b in itertools.combinations(transforms, 2):
        delta = a.inv() * b
        t, r = delta.as_components()
        assert np.linalg.norm(t) > 1e-6 or r.magnitude() > 1e-6, "two options are the same"


def check_grasp(
    gripper: GripperSpec,
    obj: ObjectSpec,
    strategy: Strategy,
    world_obj: RigidTransform,
    world_grip: RigidTransform,
) -> None:
    """The gripper at ``world_grip`` holds the object at ``world_obj`` as it physically must."""
    grip_in_obj = world_obj.inv() * world_grip  # checked through the world poses
    origin, rotation = grip_in_obj.as_components()
    axes = rotation.as_matrix()
    x_g, y_g, z_g = axes[:, 0], axes[:, 1], axes[:, 2]
    up = np.array([0.0, 0.0, 1.0])
    world_origin = world_grip.as_components()[0]
    assert np.allclose(world_obj.apply(origin), world_origin, atol=TOL)
    assert obj.mass <= gripper.capacity  # type: ignore[union-attr]
    if isinstance(gripper, VacuumGripper):
        assert strategy is Strategy.GRASP_FROM_ABOVE
        assert np.allclose(origin, [0.0, 0.0, obj.top], atol=TOL), "cup not on the top centre"
        assert parallel(z_g, -up), "cup does not face the top face"
        if gripper.needs_seal:
            shape = obj.shape
            face = min(shape.size[:2]) / 2 if isinstance(shape, BoxShape) else shape.radius
            assert face >= gripper.cup_radius, "a sealing cup overhangs the face"
        return
    assert isinstance(gripper, ParallelJawGripper)
    assert inside(obj, origin), "the fingertips' centre is not inside the object"
    width = reach(obj, origin, y_g) + reach(obj, origin, -y_g)
    assert gripper.min_opening < width <= gripper.max_opening + 1e-6, f"width {width} m"
    assert reach(obj, origin, y_g) == pytest.approx(reach(obj, origin, -y_g), abs=1e-6)
    assert reach(obj, origin, -z_g) <= gripper.finger_depth + 1e-6, "the palm hits the object"
    if strategy is Strategy.GRASP_FROM_ABOVE:
        assert parallel(z_g, -up)
        assert np.allclose(origin[:2], 0.0, atol=TOL)
    else:
        assert abs(z_g @ up) < 1e-9 and abs(y_g @ up) < 1e-9 and parallel(x_g, x_g @ up * up)
        assert np.allclose(origin, 0.0, atol=TOL), "side grasp not through the axis"


def check_key_pose(
    obj: ObjectSpec,
    strategy: Strategy,
    world_obj: RigidTransform,
    world_grip: RigidTransform,
    world_key: RigidTransform,
) -> None:
    """An approach or depart gripper pose is the grasp pose moved back as ``strategy`` says."""
    g_origin, g_rot = world_grip.as_components()
    k_origin, k_rot = world_key.as_components()
    assert (g_rot.inv() * k_rot).magnitude() < 1e-9, "the key pose turns the gripper"
    shift = k_origin - g_origin
    if strategy in Z_TOOL:
        direction = -g_rot.as_matrix()[:, 2]
    else:
        direction = world_obj.as_components()[1].as_matrix()[:, 2]
    assert parallel(shift, direction)
    assert np.linalg.norm(shift) >= obj.approach_distance - 1e-9
    assert not inside(obj, world_obj.inv().apply(k_origin), margin=0.01)


def check_pair(
    gripper: GripperSpec, obj: ObjectSpec, world_obj: RigidTransform, cats: Catalogues = CATS
) -> int:
    """Check every option of a pair at an object pose; returns the number of grasp options."""
    strategies = ask(gripper.id, obj.id, QueryCode.GRASP_STRATEGY_OPTIONS_QUERY, cats=cats)
    count = 0
    if isinstance(gripper, PassiveTool):
        assert strategies == ManipQueryReply(valid_reply=False)
    assert len(set(strategies.grasp_strategy_options)) == len(strategies.grasp_strategy_options)
    for code in strategies.grasp_strategy_options:
        grasp = ask(gripper.id, obj.id, QueryCode.GET_GRASP_POSE_TRANSFORMS, code, cats=cats)
        assert grasp.valid_reply and grasp.gripper_pose_options
        check_unit_and_distinct(grasp)
        world_grips = [world_obj * to_transform(p).inv() for p in grasp.gripper_pose_options]
        for world_grip in world_grips:
            check_grasp(gripper, obj, Strategy(code), world_obj, world_grip)
        count += len(world_grips)
        for query, pose_query, kw in (
            (
                QueryCode.APPROACH_STRATEGY_OPTIONS_QUERY,
                QueryCode.GET_APPROACH_POSE_TRANSFORMS,
                "approach",
            ),
            (
                QueryCode.DEPART_STRATEGY_OPTIONS_QUERY,
                QueryCode.GET_DEPART_POSE_TRANSFORMS,
                "depart",
            ),
        ):
            options = ask(gripper.id, obj.id, query, code, cats=cats).grasp_strategy_options
            assert options and len(set(options)) == len(options)
            for option in options:
                assert (option in APPROACH_CODES) == (kw == "approach")
                approach, depart = (option, -1) if kw == "approach" else (-1, option)
                reply = ask(gripper.id, obj.id, pose_query, code, approach, depart, cats)
                check_unit_and_distinct(reply)
                assert len(reply.gripper_pose_options) == len(world_grips)  # index-aligned
                for world_grip, pose in zip(world_grips, reply.gripper_pose_options, strict=True):
                    world_key = world_obj * to_transform(pose).inv()
                    check_key_pose(obj, Strategy(option), world_obj, world_grip, world_key)
    return count


PAIRS = [(g, o) for g in CATS.grippers.values() for o in CATS.objects.values()]
PAIR_IDS = [f"{g.name}-{o.name}" for g, o in PAIRS]
SOME_POSE = RigidTransform.from_components(
    [*example_task.BLOCK_XY, example_task.BLOCK_Z], Rotation.from_euler("z", example_task.PICK_YAW)
)


# --- the toy block's numbers --------------------------------------------------------------------

DOWN_X = (0.0, 1.0, 0.0, 0.0)  # gripper x anti-parallel to the block's x (the original's)
DOWN_TWIN = (1.0, 0.0, 0.0, 0.0)


def test_toy_block_parallel_jaw_numbers_exactly() -> None:
    g, o = GripperId.RETHINK_ELECTRIC_GRIPPER_RT, ObjectId.TOY_BLOCK_ID
    assert ask(g, o, QueryCode.GRASP_STRATEGY_OPTIONS_QUERY).grasp_strategy_options == [0]
    assert ask(g, o, QueryCode.APPROACH_STRATEGY_OPTIONS_QUERY).grasp_strategy_options == [11]
    assert ask(g, o, QueryCode.DEPART_STRATEGY_OPTIONS_QUERY).grasp_strategy_options == [12]
    assert numbers(ask(g, o, QueryCode.GET_GRASP_POSE_TRANSFORMS)) == [
        ((0.0, 0.0, 0.0), DOWN_X),
        ((0.0, 0.0, 0.0), DOWN_TWIN),
    ]
    for code in (QueryCode.GET_APPROACH_POSE_TRANSFORMS, QueryCode.GET_DEPART_POSE_TRANSFORMS):
        assert numbers(ask(g, o, code)) == [((0.0, 0.0, 0.1), DOWN_X), ((0.0, 0.0, 0.1), DOWN_TWIN)]
    # the fingers (the gripper's y) close across the block's 0.035 m side (its y)
    for pose in ask(g, o, QueryCode.GET_GRASP_POSE_TRANSFORMS).gripper_pose_options:
        y_in_block = to_transform(pose).inv().as_components()[1].as_matrix()[:, 1]
        assert abs(abs(y_in_block[1]) - 1.0) < 1e-12


@pytest.mark.parametrize("gripper", [GripperId.STICKY_FINGERS, GripperId.DUMMY_VACUUM_GRIPPER])
def test_toy_block_vacuum_numbers_exactly(gripper: int) -> None:
    o = ObjectId.TOY_BLOCK_ID
    assert ask(gripper, o, QueryCode.GRASP_STRATEGY_OPTIONS_QUERY).grasp_strategy_options == [0]
    for code, z in (
        (QueryCode.GET_GRASP_POSE_TRANSFORMS, 0.0175),
        (QueryCode.GET_APPROACH_POSE_TRANSFORMS, 0.1175),
        (QueryCode.GET_DEPART_POSE_TRANSFORMS, 0.1175),
    ):
        got = numbers(ask(gripper, o, code))
        assert got[:2] == [((0.0, 0.0, z), DOWN_X), ((0.0, 0.0, z), DOWN_TWIN)]
        assert len(got) > 2 and all(position == (0.0, 0.0, z) for position, _ in got)


def test_block_approach_is_a_tenth_of_a_metre_above_the_grasp() -> None:
    for gripper in (1, 4, 5):
        grasps = ask(gripper, 1000, QueryCode.GET_GRASP_POSE_TRANSFORMS).gripper_pose_options
        approaches = ask(gripper, 1000, QueryCode.GET_APPROACH_POSE_TRANSFORMS)
        for grasp, approach in zip(grasps, approaches.gripper_pose_options, strict=True):
            g = SOME_POSE * to_transform(grasp).inv()
            a = SOME_POSE * to_transform(approach).inv()
            shift = a.as_components()[0] - g.as_components()[0]
            assert np.allclose(shift, [0.0, 0.0, 0.1], atol=1e-12)  # the block lies flat


# --- physics of every pair ----------------------------------------------------------------------


@pytest.mark.parametrize(("gripper", "obj"), PAIRS, ids=PAIR_IDS)
def test_every_pair_puts_the_gripper_where_it_must_be(
    gripper: GripperSpec, obj: ObjectSpec
) -> None:
    count = check_pair(gripper, obj, SOME_POSE)
    expected_none = isinstance(gripper, PassiveTool) or (
        isinstance(gripper, ParallelJawGripper) and obj.id == ObjectId.COKE_CAN_UPRIGHT
    )
    assert (count == 0) == expected_none


@settings(max_examples=60, deadline=None)
@given(
    pair=st.sampled_from(PAIRS),
    position=st.tuples(*[st.floats(-3.0, 3.0)] * 3),
    quat=st.tuples(*[st.floats(-1.0, 1.0)] * 4).filter(lambda q: np.linalg.norm(q) > 0.1),
)
def test_any_object_pose(
    pair: tuple[GripperSpec, ObjectSpec],
    position: tuple[float, float, float],
    quat: tuple[float, float, float, float],
) -> None:
    world_obj = RigidTransform.from_components(position, Rotation.from_quat(quat))
    check_pair(*pair, world_obj)


def test_the_can_is_too_wide_for_baxters_fingers() -> None:
    reply = ask(4, 1001, QueryCode.GRASP_STRATEGY_OPTIONS_QUERY)
    assert reply == ManipQueryReply(valid_reply=False)
    assert ask(4, 1001, QueryCode.GET_GRASP_POSE_TRANSFORMS) == ManipQueryReply(valid_reply=False)


def test_shipped_catalogue_facts() -> None:
    sticky = CATS.grippers[GripperId.STICKY_FINGERS]
    assert isinstance(sticky, VacuumGripper)
    assert (sticky.cup_radius, sticky.capacity, sticky.needs_seal) == (0.04, 10.0, False)
    baxter = CATS.grippers[GripperId.RETHINK_ELECTRIC_GRIPPER_RT]
    assert isinstance(baxter, ParallelJawGripper)
    assert baxter.min_opening < 0.035 <= baxter.max_opening
    dummy = CATS.grippers[GripperId.DUMMY_VACUUM_GRIPPER]
    assert isinstance(dummy, VacuumGripper) and dummy.needs_seal
    assert isinstance(CATS.grippers[6], PassiveTool)
    block = CATS.objects[ObjectId.TOY_BLOCK_ID]
    assert block.shape == BoxShape(size=(0.2, 0.035, 0.035)) and block.mass == 0.1
    can = CATS.objects[ObjectId.COKE_CAN_UPRIGHT]
    assert (can.shape.diameter, can.shape.height, can.mass) == (0.066, 0.122, 0.39)  # type: ignore[union-attr]
    for folder in ("grippers", "objects"):
        assert (BUILTIN_ROOT / folder / "__init__.py").is_file()  # shipped as package data


# --- options: default first ---------------------------------------------------------------------


@pytest.mark.parametrize(("gripper", "obj"), PAIRS, ids=PAIR_IDS)
def test_first_available_is_the_default(gripper: GripperSpec, obj: ObjectSpec) -> None:
    strategies = ask(gripper.id, obj.id, 1).grasp_strategy_options
    if not strategies:
        return
    first = strategies[0]
    assert ask(gripper.id, obj.id, 10, -1) == ask(gripper.id, obj.id, 10, first)
    approach = ask(gripper.id, obj.id, 2, first).grasp_strategy_options[0]
    assert ask(gripper.id, obj.id, 11, first) == ask(gripper.id, obj.id, 11, first, approach)
    depart = ask(gripper.id, obj.id, 3, first).grasp_strategy_options[0]
    assert ask(gripper.id, obj.id, 12, first) == ask(gripper.id, obj.id, 12, first, -1, depart)


# --- placing ------------------------------------------------------------------------------------


@settings(max_examples=30, deadline=None)
@given(
    yaw=st.floats(-math.pi, math.pi),
    position=st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(0.0, 1.5)),
    gripper=st.sampled_from([1, 4, 5]),
)
def test_placing_applies_the_same_relative_poses_to_the_desired_pose(
    yaw: float, position: tuple[float, float, float], gripper: int
) -> None:
    desired = RigidTransform.from_components(position, Rotation.from_euler("z", yaw))
    desired_pose = Pose(
        position=Point(x=position[0], y=position[1], z=position[2]),
        orientation=Quaternion(*desired.as_components()[1].as_quat()),
    )
    grasps = ask(gripper, 1000, 10).gripper_pose_options
    approaches = ask(gripper, 1000, 11).gripper_pose_options
    departs = ask(gripper, 1000, 12).gripper_pose_options
    for held, approach, depart in zip(grasps, approaches, departs, strict=True):
        place = to_transform(gripper_pose(desired_pose, held))
        # the object, held at T_grip_obj = held, ends exactly at the desired pose
        end = place * to_transform(held)
        assert (end.inv() * desired).as_components()[1].magnitude() < 1e-9
        assert np.allclose(end.as_components()[0], position, atol=1e-9)
        for key in (approach, depart):  # 0.1 m above the place pose, same orientation
            above = to_transform(gripper_pose(desired_pose, key))
            shift = above.as_components()[0] - place.as_components()[0]
            assert np.allclose(shift, [0.0, 0.0, 0.1], atol=1e-9)


def test_the_block_may_be_placed_with_either_twin() -> None:
    block = CATS.objects[1000]
    grasps = ask(4, 1000, 10).gripper_pose_options
    assert placement_equivalents(block, grasps[0], grasps) == [0, 1]
    vacuum = ask(1, 1000, 10).gripper_pose_options
    assert placement_equivalents(block, vacuum[0], vacuum) == [0, 1]
    assert placement_equivalents(block, vacuum[2], vacuum) == [2, 3]
    can = CATS.objects[1001]
    on_can = ask(1, 1001, 10).gripper_pose_options
    assert placement_equivalents(can, on_can[0], on_can) == list(range(len(on_can)))


# --- new catalogue files ------------------------------------------------------------------------


def write(root: Path, folder: str, name: str, text: str) -> None:
    (root / folder).mkdir(parents=True, exist_ok=True)
    (root / folder / name).write_text(text)


def test_new_box_and_cylinder_files_get_sensible_options(tmp_path: Path) -> None:
    write(tmp_path, "objects", "new_box.toml", NEW_BOX)
    write(tmp_path, "objects", "new_cylinder.toml", NEW_CYLINDER)
    write(tmp_path, "grippers", "wide_jaw.toml", WIDE_JAW)
    cats = load_catalogues([tmp_path])
    box, cylinder = cats.objects[2000], cats.objects[2001]
    for gripper in cats.grippers.values():
        for obj in (box, cylinder, cats.objects[1001]):
            count = check_pair(gripper, obj, SOME_POSE, cats)
            none_expected = isinstance(gripper, PassiveTool) or (gripper.id, obj.id) == (4, 1001)
            assert (count == 0) == none_expected, (gripper.name, obj.name)
    # Baxter: only the box's 0.04 m side fits its 0.048166 m opening; the cylinder both ways
    assert len(ask(4, 2000, 10, cats=cats).gripper_pose_options) == 2
    assert ask(4, 2001, 1, cats=cats).grasp_strategy_options == [0, 1]
    assert ask(4, 2001, 2, 1, cats=cats).grasp_strategy_options == [11, 21]
    assert ask(4, 2001, 3, 1, cats=cats).grasp_strategy_options == [22, 12]
    # the wide jaw straddles both sides of the box, narrower (y) first
    wide = numbers(ask(20, 2000, 10, cats=cats))
    assert len(wide) == 4 and wide[0][1] == DOWN_X
    # the wide jaw's short fingers grasp the tall cylinder 0.04 m below its top
    assert numbers(ask(20, 2001, 10, cats=cats))[0][0] == pytest.approx((0.0, 0.0, 0.075 - 0.04))


def test_catalogue_path_environment_variable(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    write(tmp_path, "objects", "new_box.toml", NEW_BOX)
    monkeypatch.setenv(CATALOGUE_PATH_ENV, str(tmp_path))
    objects = load_object_catalogue()
    assert 2000 in objects and 1000 in objects
    assert objects.source(2000) == tmp_path / "objects" / "new_box.toml"
    assert len(load_gripper_catalogue()) == len(CATS.grippers)


def test_overrides_replace_add_and_remove_strategies(tmp_path: Path) -> None:
    write(
        tmp_path,
        "objects",
        "odd.toml",
        NEW_BOX.replace("2000", "2002").replace("NEW_BOX", "ODD_BOX")
        + """
[[overrides]]
gripper_kinds = ["vacuum"]
grasp_strategy = 0
grasp_poses = [
    {position = {x = 0.01, y = 0.0, z = 0.04}, orientation = {x = 0, y = 1, z = 0, w = 0}},
]

[[overrides]]
gripper_ids = [4]
grasp_strategy = 0
grasp_poses = []
""",
    )
    cats = load_catalogues([tmp_path])
    got = numbers(ask(1, 2002, 10, cats=cats))
    assert got == [((0.01, 0.0, 0.04), DOWN_X)]
    assert numbers(ask(1, 2002, 11, cats=cats)) == [((0.01, 0.0, 0.14), DOWN_X)]
    assert ask(4, 2002, 1, cats=cats) == ManipQueryReply(valid_reply=False)


def test_baxters_capacity_is_what_its_holding_force_carries() -> None:
    """The catalogue's capacity may not promise more than the fingers' friction grip holds, with a
    factor 2 over gravity plus the hand's acceleration (~2 m/s² at the arm's limits)."""
    hardware = load_robot("baxter").gripper_hardware
    assert isinstance(hardware, FingersHardware) and hardware.holding_force is not None
    grip = 2 * hardware.friction * hardware.holding_force  # [N], two pads
    capacity = CATS.grippers[GripperId.RETHINK_ELECTRIC_GRIPPER_RT].capacity  # type: ignore[union-attr]
    assert 2.0 * capacity * (9.81 + 2.0) <= grip
    assert ask(4, ObjectId.TOY_BLOCK_ID, QueryCode.GRASP_STRATEGY_OPTIONS_QUERY).valid_reply


def test_too_heavy_is_no_answer_not_an_error(tmp_path: Path) -> None:
    write(tmp_path, "objects", "anvil.toml", NEW_BOX.replace("mass = 0.3", "mass = 50.0"))
    cats = load_catalogues([tmp_path])
    for gripper in (1, 4, 5):
        for code in (1, 2, 3, 10, 11, 12):
            assert ask(gripper, 2000, code, cats=cats) == ManipQueryReply(valid_reply=False)


def test_a_sealing_cup_needs_a_face_that_covers_it(tmp_path: Path) -> None:
    rod = NEW_BOX.replace("[0.06, 0.04, 0.08]", "[0.3, 0.02, 0.02]")
    write(tmp_path, "objects", "rod.toml", rod)
    cats = load_catalogues([tmp_path])
    assert ask(5, 2000, 1, cats=cats) == ManipQueryReply(valid_reply=False)  # 0.01 < 0.015 m
    assert ask(1, 2000, 1, cats=cats).grasp_strategy_options == [0]  # no seal: centre contact


# --- bad input ----------------------------------------------------------------------------------


def test_default_catalogues_answer_the_same() -> None:
    for code in (1, 10, 11, 12):
        request = ManipQueryRequest(object_id=1000, gripper_id=1, query_code=code)
        assert answer(request) == answer(request, CATS)
    with pytest.raises(UnknownObjectError):
        answer(ManipQueryRequest(object_id=7, gripper_id=1, query_code=10))


def test_ping_is_valid_and_empty() -> None:
    assert ask(1, 1000, QueryCode.TEST_PING) == ManipQueryReply(valid_reply=True)
    assert ask(0, 0, QueryCode.TEST_PING) == ManipQueryReply(valid_reply=True)


def test_unknown_object_lists_the_known_ones() -> None:
    with pytest.raises(UnknownObjectError) as info:
        ask(1, 4242, QueryCode.GRASP_STRATEGY_OPTIONS_QUERY)
    assert isinstance(info.value, ManipQueryError)
    assert "4242" in str(info.value)
    assert "1000 TOY_BLOCK_ID" in str(info.value) and "1001 COKE_CAN_UPRIGHT" in str(info.value)
    assert info.value.error_reply().code == ErrorCode.UNKNOWN_OBJECT


def test_unknown_gripper_lists_the_known_ones() -> None:
    with pytest.raises(UnknownGripperError) as info:
        ask(99, 1000, QueryCode.GET_GRASP_POSE_TRANSFORMS)
    assert isinstance(info.value, ManipQueryError)
    assert "1 STICKY_FINGERS" in str(info.value) and "6 PASSIVE_PUSHER" in str(info.value)
    assert info.value.error_reply().code == ErrorCode.UNKNOWN_GRIPPER


@pytest.mark.parametrize(
    ("code", "grasp", "approach", "depart", "says"),
    [
        (7, 0, -1, -1, "query_code 7"),
        (10, 1, -1, -1, "GRASP_FROM_SIDE"),  # the block has no side grasp
        (2, 11, -1, -1, "grasp_option 11"),  # an approach code is no grasp strategy
        (11, 0, 21, -1, "APPROACH_LATERAL_SLIDE"),  # not for a grasp from above
        (12, 0, -1, 11, "depart_option 11"),
        (11, 0, 12, -1, "approach_option 12"),
    ],
)
def test_invalid_requests(code: int, grasp: int, approach: int, depart: int, says: str) -> None:
    with pytest.raises(InvalidRequestError, match=says) as info:
        ask(4, 1000, code, grasp, approach, depart)
    assert info.value.error_reply().code == ErrorCode.INVALID_REQUEST


@pytest.mark.parametrize("code", [1, 2, 3, 10, 11, 12])
def test_a_passive_tool_has_no_answer(code: int) -> None:
    assert ask(6, 1000, code) == ManipQueryReply(valid_reply=False)
    if code != QueryCode.GRASP_STRATEGY_OPTIONS_QUERY:  # a malformed option is still an error
        with pytest.raises(InvalidRequestError):
            ask(6, 1000, code, grasp=12)


@pytest.mark.parametrize(("gripper", "obj"), PAIRS, ids=PAIR_IDS)
def test_replies_go_over_the_wire_unchanged(gripper: GripperSpec, obj: ObjectSpec) -> None:
    for code in (1, 10, 11, 12):
        reply = ask(gripper.id, obj.id, code, -1)
        for codec in (msgspec.json, msgspec.msgpack):
            assert codec.decode(codec.encode(reply), type=ManipQueryReply) == reply


# --- catalogue errors ---------------------------------------------------------------------------


def test_duplicate_id_names_both_files(tmp_path: Path) -> None:
    write(tmp_path, "objects", "clash.toml", NEW_BOX.replace("2000", "1000"))
    with pytest.raises(CatalogueError, match=r"clash\.toml.*1000.*toy_block\.toml"):
        load_object_catalogue([tmp_path])


@pytest.mark.parametrize(
    "text",
    [
        NEW_BOX + "colour = 'red'\n",  # unknown field
        NEW_BOX.replace("mass = 0.3", "mass = -1.0"),
        NEW_BOX.replace('type = "box"', 'type = "sphere"'),
        NEW_BOX + "[[symmetries]]\naxis = 'z'\nfold = 5\n",
        NEW_BOX + "[[symmetries]]\naxis = 'z'\nfold = 3\n[[symmetries]]\naxis = 'x'\nfold = 3\n",
        NEW_BOX + "[[overrides]]\ngrasp_strategy = 0\ngrasp_poses = []\n",  # names no gripper
        "id = 2000\nname = [",
    ],
)
def test_malformed_object_files_are_refused(tmp_path: Path, text: str) -> None:
    write(tmp_path, "objects", "bad.toml", text)
    with pytest.raises(CatalogueError, match=r"bad\.toml"):
        load_object_catalogue([tmp_path])


def test_malformed_gripper_file_is_refused(tmp_path: Path) -> None:
    write(tmp_path, "grippers", "bad.toml", WIDE_JAW.replace("0.085", "-0.01"))
    with pytest.raises(CatalogueError, match=r"bad\.toml"):
        load_gripper_catalogue([tmp_path])
    write(tmp_path, "grippers", "bad.toml", WIDE_JAW.replace('"parallel_jaw"', '"magnet"'))
    with pytest.raises(CatalogueError, match=r"bad\.toml"):
        load_gripper_catalogue([tmp_path])


def test_a_root_without_catalogue_folders_is_refused(tmp_path: Path) -> None:
    with pytest.raises(CatalogueError, match="neither"):
        load_catalogues([tmp_path / "nowhere"])

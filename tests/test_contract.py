"""The wire contract: every message round-trips in msgpack and JSON; validation rules."""

from __future__ import annotations

import math
from typing import Any

import msgspec
import pytest
from hypothesis import given
from hypothesis import strategies as st

from schemas import keys, registry
from schemas.action import (
    CancelReply,
    FeedbackMessage,
    GoalIdRequest,
    GoalStatusEntry,
    ResultReply,
    SendGoalReply,
    SendGoalRequest,
    StatusMessage,
)
from schemas.camera import CameraInfo, CameraInfoRequest, DepthImage, DepthRequest, ImageHeader
from schemas.cart_move import CartMoveFeedback, CartMoveGoal, CartMoveResult
from schemas.codes import (
    ActionCode,
    CartCommand,
    FindCode,
    GoalStatus,
    GripperId,
    ObjectId,
    QueryCode,
)
from schemas.coordinator import CoordinatorFeedback, CoordinatorGoal, CoordinatorResult
from schemas.errors import ErrorReply
from schemas.frames import FrameRequest
from schemas.geometry import (
    Header,
    Point,
    Pose,
    PoseStamped,
    Quaternion,
    Transform,
    TransformStamped,
)
from schemas.gripper import GripperReply, GripperRequest
from schemas.introspection import Endpoint, NodeInfo
from schemas.manip_query import ManipQueryReply, ManipQueryRequest
from schemas.object_finder import FindReply, FindRequest, FoundObject
from schemas.object_grabber import ObjectGrabberFeedback, ObjectGrabberGoal, ObjectGrabberResult
from schemas.params import ParamSetRequest, ParamTable, ParamValueReply
from schemas.sim import (
    Empty,
    FingersCommand,
    FingersState,
    HardwareState,
    ListModels,
    ModelList,
    ModelName,
    ModelPart,
    ModelState,
    Ok,
    Snapshot,
    SnapshotReply,
    SpawnModel,
    VacuumCommand,
    VacuumState,
)
from schemas.trajectory import (
    Clock,
    FollowJointTrajectoryFeedback,
    FollowJointTrajectoryGoal,
    FollowJointTrajectoryResult,
    JointState,
    JointTrajectory,
    TrajectoryPoint,
)
from schemas.viewer import GoalKeyPoses

GID = "0f8fad5b-d9cb-469f-a165-70867728950e"
POSE = Pose(Point(0.5, -0.35, 0.7921), Quaternion(0.0, 0.0, 0.8415, 0.5403))
STAMPED = PoseStamped(POSE, Header("system_ref_frame", 1.5))
TRAJ = JointTrajectory(["a", "b"], [TrajectoryPoint([0.0, 1.0], 0.0), TrajectoryPoint([1, 2], 1.0)])

EXAMPLES: dict[str, Any] = {
    "Point": Point(1.0, 2.0, 3.0),
    "Quaternion": Quaternion(0.0, 1.0, 0.0, 0.0),
    "Pose": POSE,
    "Header": Header(),
    "PoseStamped": STAMPED,
    "Transform": Transform(Point(0, 0, 0.91)),
    "TransformStamped": TransformStamped(Header("world"), "torso", Transform(Point(0, 0, 0.91))),
    "ErrorReply": ErrorReply("unknown_frame", "no frame"),
    "SendGoalRequest": SendGoalRequest(GID, {"action_code": 1}),
    "SendGoalReply": SendGoalReply(GID, False, "busy"),
    "GoalIdRequest": GoalIdRequest(GID),
    "ResultReply": ResultReply(GID, 4, {"return_code": 0}),
    "CancelReply": CancelReply(0, [GID]),
    "FeedbackMessage": FeedbackMessage(GID, {"stage": "approach", "progress": 0.5}),
    "GoalStatusEntry": GoalStatusEntry(GID, 2),
    "StatusMessage": StatusMessage([GoalStatusEntry(GID, 2)]),
    "ParamValueReply": ParamValueReply("gripper_id", 1),
    "ParamSetRequest": ParamSetRequest(4),
    "FrameRequest": FrameRequest("world", "system_ref_frame"),
    "ManipQueryRequest": ManipQueryRequest(1000, 1, 10, 0),
    "ManipQueryReply": ManipQueryReply(True, [0, 1], [POSE]),
    "GripperRequest": GripperRequest(4, 0.03, 0.01),
    "GripperReply": GripperReply(True, True, "holding"),
    "TrajectoryPoint": TrajectoryPoint([0.1], 0.5, [0.0], [0.0]),
    "JointTrajectory": TRAJ,
    "FollowJointTrajectoryGoal": FollowJointTrajectoryGoal(TRAJ),
    "FollowJointTrajectoryResult": FollowJointTrajectoryResult(-5, "goal tolerance"),
    "FollowJointTrajectoryFeedback": FollowJointTrajectoryFeedback(0.5, 1.0, [0.001]),
    "JointState": JointState(1.0, ["a"], [0.1], [0.0]),
    "Clock": Clock(12.5),
    "CartMoveGoal": CartMoveGoal(22, STAMPED, [0.0, 0.0, -0.1], [], [0.1] * 6, 1.0, 0.5, "p1"),
    "CartMoveResult": CartMoveResult(0, "ok", "p1", 1.2, [0.1] * 6, STAMPED),
    "CartMoveFeedback": CartMoveFeedback(0.3, 0.4, "executing"),
    "ObjectGrabberGoal": ObjectGrabberGoal(101, 1000, STAMPED, 0, 1.0),
    "ObjectGrabberResult": ObjectGrabberResult(0, "ok", 4.8),
    "ObjectGrabberFeedback": ObjectGrabberFeedback("descend", 0.4, ""),
    "ModelName": ModelName("toy_block"),
    "ModelState": ModelState("toy_block", POSE),
    "Empty": Empty(),
    "ModelList": ModelList(["table", "toy_block"]),
    "ListModels": ListModels(details=True),
    "ModelPart": ModelPart("table/top", "box", [0.913, 0.913, 0.03], 0.0, POSE),
    "SpawnModel": SpawnModel("can", "cylinder", [0.066, 0.122], 0.39, POSE),
    "Snapshot": Snapshot(320, 240, [2.0, 0.0, 1.5], [0.5, 0.0, 0.8]),
    "SnapshotReply": SnapshotReply(b"\x89PNG"),
    "Ok": Ok(),
    "VacuumCommand": VacuumCommand(True),
    "VacuumState": VacuumState(True, "toy_block"),
    "FingersCommand": FingersCommand(0.02, 20.0),
    "FingersState": FingersState(0.035, True, 0.0, False),
    "HardwareState": HardwareState(VacuumState(False), None),
    "GoalKeyPoses": GoalKeyPoses(GID, 101, 1000, STAMPED, STAMPED, STAMPED, STAMPED),
    "CameraInfoRequest": CameraInfoRequest(),
    "CameraInfo": CameraInfo(640, 480, 525.0, 525.0, 320.0, 239.0, 0.001, 0.5, 4.0, STAMPED),
    "DepthRequest": DepthRequest(True),
    "ImageHeader": ImageHeader("camera_optical_frame", 2.5),
    "DepthImage": DepthImage(ImageHeader("camera_optical_frame", 2.5), 2, 1, b"\x01\x02\x03\x04"),
    "FindRequest": FindRequest(1000, 0.775),
    "FoundObject": FoundObject(1000, STAMPED, 0.0012),
    "FindReply": FindReply(1, STAMPED, [FoundObject(1000, STAMPED, 0.0012)], 0.775, "found"),
    "ParamTable": ParamTable({"gripper_id": 1, "name": "x"}),
    "Endpoint": Endpoint("joint_states", "JointState"),
    "NodeInfo": NodeInfo(
        "executor", "ur10", [Endpoint("sim/reset", "Empty")], [], [Endpoint("clock", "Clock")]
    ),
    "CoordinatorGoal": CoordinatorGoal(5, 1000, dropoff_frame=STAMPED, stack_on=1000),
    "CoordinatorResult": CoordinatorResult(0, 0, 1, STAMPED, None, "ok"),
    "CoordinatorFeedback": CoordinatorFeedback(3, "grab", 0.5, "grasp"),
}


def test_every_message_has_an_example() -> None:
    assert sorted(EXAMPLES) == sorted(registry.messages())


@pytest.mark.parametrize("name", sorted(EXAMPLES))
@pytest.mark.parametrize("codec", [msgspec.json, msgspec.msgpack], ids=["json", "msgpack"])
def test_round_trip(name: str, codec: Any) -> None:
    value = EXAMPLES[name]
    decoded = codec.decode(codec.encode(value), type=type(value))
    assert decoded == value


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_schema_is_printable(name: str) -> None:
    schema = registry.schema(name)
    assert "$defs" in schema or "properties" in schema


def test_defaults_match_the_contract() -> None:
    req = msgspec.json.decode(
        b'{"object_id": 1000, "gripper_id": 1, "query_code": 1}', type=ManipQueryRequest
    )
    assert (req.grasp_option, req.approach_option, req.depart_option) == (0, -1, -1)
    stamped = msgspec.json.decode(b'{"pose": {"position": {"x":1,"y":2,"z":3}}}', type=PoseStamped)
    assert stamped.header.frame_id == "system_ref_frame"
    assert stamped.pose.orientation.w == 1.0
    goal = msgspec.json.decode(b'{"command_code": 20}', type=CartMoveGoal)
    assert goal.speed_factor == 1.0 and goal.q_start == [] and goal.des_pose_gripper is None


def test_codes_keep_the_original_numbers() -> None:
    assert GripperId.STICKY_FINGERS == 1 and GripperId.RETHINK_ELECTRIC_GRIPPER_RT == 4
    assert ObjectId.TOY_BLOCK_ID == 1000 and ActionCode.SET_SPEED_FACTOR == 11
    assert QueryCode.GET_GRASP_POSE_TRANSFORMS == 10 and CartCommand.EXECUTE_PLANNED_PATH == 100
    assert GoalStatus.ABORTED == 6
    assert ObjectId.TABLE_SURFACE == 1002 and FindCode.OBJECT_CODE_NOT_RECOGNIZED == 2
    request = msgspec.json.decode(b'{"object_id": 1002}', type=FindRequest)
    assert request.surface_ht is None
    # the wire carries plain integers
    assert msgspec.json.encode(ManipQueryRequest(ObjectId.TOY_BLOCK_ID, 1, 1)).startswith(
        b'{"object_id":1000'
    )


def test_quaternion_within_tolerance_is_normalised() -> None:
    # the original client's quaternion has norm 1.00028
    q = msgspec.json.decode(b'{"x":0,"y":0,"z":0.8418,"w":0.5405}', type=Quaternion)
    assert math.isclose(math.sqrt(q.x**2 + q.y**2 + q.z**2 + q.w**2), 1.0, abs_tol=1e-12)


@pytest.mark.parametrize("payload", [b'{"x":0,"y":0,"z":0,"w":0.5}', b'{"x":0,"y":0,"z":0,"w":0}'])
def test_quaternion_far_from_unit_is_rejected(payload: bytes) -> None:
    with pytest.raises(msgspec.ValidationError, match="quaternion norm"):
        msgspec.json.decode(payload, type=Quaternion)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_numbers_are_rejected(bad: float) -> None:
    data = msgspec.msgpack.encode({"x": bad, "y": 0.0, "z": 0.0})
    with pytest.raises(msgspec.ValidationError):
        msgspec.msgpack.decode(data, type=Point)
    with pytest.raises((msgspec.ValidationError, msgspec.DecodeError)):
        msgspec.json.decode(b'{"x": 1e999, "y": 0, "z": 0}', type=Point)


def test_unknown_fields_are_rejected() -> None:
    with pytest.raises(msgspec.ValidationError, match="objct_id"):
        msgspec.json.decode(
            b'{"objct_id": 1, "gripper_id": 1, "query_code": 0}', type=ManipQueryRequest
        )


def test_goal_ids_must_be_lowercase_uuids() -> None:
    with pytest.raises(msgspec.ValidationError):
        msgspec.json.decode(b'{"goal_id": "ABC", "goal": {}}', type=SendGoalRequest)


@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1))
def test_quaternion_rule_property(x: float, y: float, z: float, w: float) -> None:
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    data = msgspec.json.encode({"x": x, "y": y, "z": z, "w": w})
    if abs(norm - 1.0) <= 0.0099:
        q = msgspec.json.decode(data, type=Quaternion)
        assert math.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1.0, abs_tol=1e-9)
    elif abs(norm - 1.0) > 0.0101:
        with pytest.raises(msgspec.ValidationError):
            msgspec.json.decode(data, type=Quaternion)


def test_keys() -> None:
    assert keys.service_key("ur10", "manip_query") == "grabber/ur10/manip_query"
    assert keys.param_set_key("ur10", "gripper_id") == "grabber/ur10/params/gripper_id/set"
    assert keys.sim_key("baxter", "reset") == "grabber/baxter/sim/reset"
    assert keys.action_key("grabber/ur10/cart_move", "send_goal") == (
        "grabber/ur10/cart_move/_action/send_goal"
    )
    assert keys.resolve("frames", "ur10") == "grabber/ur10/frames"
    assert keys.resolve("grabber/x/frames", "ur10") == "grabber/x/frames"
    with pytest.raises(ValueError):
        keys.fleet_prefix("bad/name")


def test_a_spawn_larger_than_the_world_is_refused() -> None:
    request = (
        b'{"model_name": "slab", "shape": "box", "size": [100, 1, 1], "mass": 1,'
        b' "pose": {"position": {"x": 0, "y": 0, "z": 50}}}'
    )
    with pytest.raises(msgspec.ValidationError, match=r"<= 10\.0"):
        msgspec.json.decode(request, type=SpawnModel)
    assert msgspec.json.decode(request.replace(b"100", b"10"), type=SpawnModel).size[0] == 10

"""Process level: the depth camera (executor) and object_finder on both robots, compared with the
simulator's ground truth (``sim/get_model_state``) through plain Zenoh JSON queries."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest
from arm_placement import arm_joints, gripper_target, move_joints, place_at_block
from conftest import Bus, latest_joints, run_cli
from numpy.typing import NDArray
from PIL import Image

from objectgrabber import transforms as tf
from objectgrabber.depth_cloud import depth_array
from objectgrabber.sdk import ObjectFinder, connect
from objectgrabber.sdk.gripper import GripperClient
from objectgrabber.sdk.sim import SimClient
from robots.catalogue import load_object_catalogue
from robots.spec import load_robot
from schemas.geometry import Pose
from schemas.sim import SpawnModel
from services.cart_move.kinematics import arm_kinematics
from services.object_finder import finder as finder_core
from services.object_finder.cloud import point_cloud
from services.object_finder.config import load_config
from services.object_finder.self_filter import SelfFilter

pytestmark = pytest.mark.slow

TABLE_TOP = 0.775  # [m]
BLOCK_SIZE = [0.2, 0.035, 0.035]  # [m]
CAN_SIZE = [0.066, 0.122]  # [m] diameter, height
BLOCK_Z = TABLE_TOP + BLOCK_SIZE[2] / 2
CAN_Z = TABLE_TOP + CAN_SIZE[1] / 2


@pytest.fixture(scope="module", params=["ur10", "baxter"])
def fleet(request: pytest.FixtureRequest, module_bus: Bus) -> Iterator[tuple[Bus, str]]:
    name = request.param
    executor = module_bus.service("services.executor", name, "--rate", "max", timeout=90)
    finder = module_bus.service("services.object_finder", name, timeout=30)
    yield module_bus, name
    finder.stop()
    executor.stop()


def query(bus: Bus, key: str, payload: Any, timeout: float = 15.0) -> tuple[bool, Any]:
    """One plain Zenoh query with a JSON payload: (ok, decoded JSON reply)."""
    replies = list(
        bus.session.get(
            key, payload=json.dumps(payload).encode(), encoding="application/json", timeout=timeout
        )
    )
    assert replies, f"no reply on {key}"
    reply = replies[0]
    sample = reply.ok if reply.ok is not None else reply.err
    assert sample is not None
    return reply.ok is not None, json.loads(sample.payload.to_bytes())


def find(bus: Bus, fleet: str, object_id: int) -> dict[str, Any]:
    ok, reply = query(bus, f"grabber/{fleet}/object_finder", {"object_id": object_id})
    assert ok, reply
    return reply


def plain(pose: dict[str, Any] | Pose) -> dict[str, Any]:
    """A pose as JSON-like builtins (a reply's pose already is)."""
    return pose if isinstance(pose, dict) else msgspec.to_builtins(pose)


def yaw_of(pose: dict[str, Any] | Pose) -> float:
    q = plain(pose)["orientation"]
    return math.atan2(2 * (q["w"] * q["z"] + q["x"] * q["y"]), 1 - 2 * (q["y"] ** 2 + q["z"] ** 2))


def position(pose: dict[str, Any] | Pose) -> NDArray[np.float64]:
    p = plain(pose)["position"]
    return np.array([p["x"], p["y"], p["z"]])


def errors(found: dict[str, Any], truth: Pose, period: float) -> tuple[float, float]:
    """Position [m] and yaw [deg] error of a found pose against the truth (yaw mod ``period``)."""
    pose = found["object_pose"]["pose"]
    distance = float(np.linalg.norm(position(pose) - position(truth)))
    if period == 0.0:
        return distance, 0.0
    d = (yaw_of(pose) - yaw_of(truth) + period / 2) % period - period / 2
    return distance, abs(math.degrees(d))


def check_three(
    every: dict[str, Any], truth: dict[str, Pose], max_distance: float, max_yaw: float
) -> None:
    """Two blocks and a can found, each within ``max_distance`` [m] and ``max_yaw`` [deg] of
    the nearest model of its kind."""
    assert every["found_object_code"] == 1, every["message"]
    assert sorted(o["object_id"] for o in every["objects"]) == [1000, 1000, 1001]
    for obj in every["objects"]:
        candidates = ["can"] if obj["object_id"] == 1001 else ["toy_block", "block_b"]
        seen = position(obj["object_pose"]["pose"])
        nearest = min(candidates, key=lambda n: float(np.linalg.norm(seen - position(truth[n]))))
        period = 0.0 if nearest == "can" else math.pi
        distance, yaw_error = errors(obj, truth[nearest], period)
        assert distance <= max_distance and yaw_error <= max_yaw, (nearest, distance, yaw_error)
        assert obj["fit_error"] < 0.004


def spawn(bus: Bus, fleet: str, name: str, shape: str, x: float, y: float, yaw: float) -> None:
    sim = SimClient(bus.session, fleet)
    size, z = (BLOCK_SIZE, BLOCK_Z) if shape == "box" else (CAN_SIZE, CAN_Z)
    if name in sim.list_models():
        sim.set_model_state(name, tf.yaw_pose(x, y, z, yaw))
        return
    mass = 0.1 if shape == "box" else 0.39
    request = SpawnModel(name, shape, list(size), mass, tf.yaw_pose(x, y, z, yaw))  # type: ignore[arg-type]
    ok, reply = query(bus, f"grabber/{fleet}/sim/spawn_model", msgspec.to_builtins(request))
    assert ok, reply


def remove(bus: Bus, fleet: str, *names: str) -> None:
    for name in names:
        query(bus, f"grabber/{fleet}/sim/delete_model", {"model_name": name})


def test_camera_info_and_depth(fleet: tuple[Bus, str]) -> None:
    bus, name = fleet
    ok, info = query(bus, f"grabber/{name}/camera/info", {})
    assert ok and info["width"] == 640 and info["height"] == 480 and info["fx"] == 525.0
    assert info["frame_id"] == "camera_optical_frame" and info["depth_scale"] == 0.001
    camera = position(info["pose"]["pose"])
    assert np.allclose(camera, [1.45, -0.2, 1.55])
    image = ObjectFinder(bus.session, name).depth_image()
    depth = np.frombuffer(image.depth, dtype="<u2").reshape(480, 640)
    # the optical axis meets the table top at its target, 1.149 m away
    expected = np.linalg.norm(camera - [0.6, -0.2, TABLE_TOP])
    assert abs(np.median(depth[235:245, 315:325]) * 0.001 - expected) < 0.004
    assert image.header.frame_id == "camera_optical_frame" and image.rgb_png == b""


def test_finds_the_block_at_random_poses(fleet: tuple[Bus, str]) -> None:
    bus, name = fleet
    sim = SimClient(bus.session, name)
    rng = np.random.default_rng(18)
    found_errors = []
    for _ in range(10):
        x, y, yaw = rng.uniform(0.5, 0.85), rng.uniform(-0.34, 0.1), rng.uniform(-math.pi, math.pi)
        sim.set_model_state("toy_block", tf.yaw_pose(x, y, BLOCK_Z, yaw))
        reply = find(bus, name, 1000)
        truth = sim.get_model_state("toy_block")
        assert reply["found_object_code"] == 1, reply["message"]
        assert len(reply["objects"]) == 1 and reply["objects"][0]["object_id"] == 1000
        assert reply["object_pose"] == reply["objects"][0]["object_pose"]
        assert reply["object_pose"]["header"]["frame_id"] == "system_ref_frame"
        yaw_found = yaw_of(reply["object_pose"]["pose"])
        assert -math.pi / 2 <= yaw_found < math.pi / 2  # folded by the block's symmetry
        distance, yaw_error = errors(reply, truth, math.pi)
        assert distance < 0.003 and yaw_error < 1.5, (x, y, yaw, distance, yaw_error)
        found_errors.append((distance, yaw_error))
    p95 = np.percentile(np.array(found_errors), 95, axis=0)
    assert p95[0] <= 0.002 and p95[1] <= 1.0, p95


def test_finds_the_table_surface(fleet: tuple[Bus, str]) -> None:
    bus, name = fleet
    reply = find(bus, name, 1002)
    assert reply["found_object_code"] == 1, reply["message"]
    assert abs(reply["surface_ht"] - TABLE_TOP) < 0.002
    centre = position(reply["object_pose"]["pose"])
    assert abs(centre[2] - TABLE_TOP) < 0.002 and 0.39 < centre[0] < 1.31


def test_refuses_what_is_not_there(fleet: tuple[Bus, str]) -> None:
    bus, name = fleet
    reply = find(bus, name, 1001)  # no can in the world
    assert reply["found_object_code"] == 0 and reply["object_pose"] is None
    assert "none matches a cylinder 0.066 across, 0.122 tall" in reply["message"]
    assert "on the surface at z 0.77" in reply["message"]
    unknown = find(bus, name, 5)
    assert unknown["found_object_code"] == 2 and "1000 TOY_BLOCK_ID" in unknown["message"]
    ok, error = query(bus, f"grabber/{name}/object_finder", {"object_id": "block"})
    assert not ok and error["code"] == "invalid_request"
    ok, error = query(bus, f"grabber/{name}/object_finder", {"object_id": -3})
    assert not ok and error["code"] == "invalid_request"
    assert find(bus, name, 1000)["found_object_code"] == 1  # still serving


def test_several_objects_at_once(fleet: tuple[Bus, str]) -> None:
    bus, name = fleet
    sim = SimClient(bus.session, name)
    sim.set_model_state("toy_block", tf.yaw_pose(0.55, -0.3, BLOCK_Z, 0.4))
    spawn(bus, name, "block_b", "box", 0.8, -0.05, -1.1)
    spawn(bus, name, "can", "cylinder", 0.62, 0.08, 0.0)
    try:
        every = find(bus, name, 0)
        truth = sim.get_model_states(["toy_block", "block_b", "can"])
        check_three(every, truth, 0.003, 1.5)
        blocks = find(bus, name, 1000)
        assert len(blocks["objects"]) == 2
        fits = [o["fit_error"] for o in blocks["objects"]]
        assert fits == sorted(fits)  # best fit first
    finally:
        remove(bus, name, "block_b", "can")


def test_touching_objects(fleet: tuple[Bus, str]) -> None:
    """Two blocks side by side (long faces touching, 40 mm along) and a can against one block's
    end: away from the camera, then toward it, where the can's shadow hides both blocks' ends
    (the finder took a block slid along its axis, or missed it, before it used the space the
    camera saw through)."""
    bus, name = fleet
    sim = SimClient(bus.session, name)
    x, y, yaw = 0.62, -0.2, 0.3
    c, s = math.cos(yaw), math.sin(yaw)
    try:
        for side in (1.0, -1.0):  # the can at the end away from the camera (+x), then nearer
            remove(bus, name, "block_b", "can")
            sim.set_model_state("toy_block", tf.yaw_pose(x, y, BLOCK_Z, yaw))
            along = 0.04 * side
            spawn(
                bus,
                name,
                "block_b",
                "box",
                x - s * 0.0352 + c * along,
                y + c * 0.0352 + s * along,
                yaw,
            )
            spawn(bus, name, "can", "cylinder", x - side * c * 0.1332, y - side * s * 0.1332, 0.0)
            every = find(bus, name, 0)
            truth = sim.get_model_states(["toy_block", "block_b", "can"])
            check_three(every, truth, 0.005, 3.0)
    finally:
        remove(bus, name, "block_b", "can")


def test_a_floating_object_is_not_resting(fleet: tuple[Bus, str]) -> None:
    """Static boxes in the air (as a gripper would hold them) are not reported: a block 5 cm
    up, and a 10 mm plate whose top is at a resting block's height (the surface shows under it)."""
    bus, name = fleet
    SimClient(bus.session, name).set_model_state("toy_block", tf.yaw_pose(0.5, -0.35, BLOCK_Z, 2.0))
    for model, size, x, z in (
        ("lifted", BLOCK_SIZE, 0.7, BLOCK_Z + 0.05),
        ("plate", [0.2, 0.035, 0.01], 0.55, TABLE_TOP + 0.03),
    ):
        pose = tf.yaw_pose(x, 0.05, z, 0.2)
        request = SpawnModel(model, "box", list(size), 0.0, pose)
        ok, reply = query(bus, f"grabber/{name}/sim/spawn_model", msgspec.to_builtins(request))
        assert ok, reply
    try:
        reply = find(bus, name, 0)
        poses = [position(o["object_pose"]["pose"]) for o in reply["objects"]]
        assert len(poses) == 1 and np.linalg.norm(poses[0][:2] - [0.5, -0.35]) < 0.05, poses
    finally:
        remove(bus, name, "lifted", "plate")


def test_cli_and_sdk(fleet: tuple[Bus, str], tmp_path: Path) -> None:
    bus, name = fleet
    out = run_cli(bus, "find", name, "TOY_BLOCK_ID")
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("1 OBJECT_FOUND") and "1000 TOY_BLOCK_ID: x" in out.stdout
    out = run_cli(bus, "find", name, "COKE_CAN_UPRIGHT")
    assert out.returncode == 1 and out.stdout.startswith("0 OBJECT_NOT_FOUND")
    out = run_cli(bus, "find", name, "TABLE_SURFACE", "--json")
    assert out.returncode == 0 and abs(json.loads(out.stdout)["surface_ht"] - TABLE_TOP) < 0.002
    out = run_cli(bus, "sim", "snapshot", name, "--depth", "-o", str(tmp_path / "depth.png"))
    assert out.returncode == 0, out.stderr
    grey = np.asarray(Image.open(tmp_path / "depth.png"))
    assert (
        grey.shape == (480, 640) and grey[240, 320] > grey[5, 5]
    )  # the table nearer than the floor
    session = connect([bus.endpoint])
    try:
        finder = ObjectFinder(session, name)
        height = finder.surface_height()
        assert height is not None and abs(height - TABLE_TOP) < 0.002
        assert [o.object_id for o in finder.objects()] == [1000]
    finally:
        session.close()


def _robot_points_seen(bus: Bus, fleet: str) -> int:
    """The camera's image now through the finder's steps in this process: how many of the
    raised points resting on the surface (what the segmentation takes) the self-filter removes
    at the newest joint state. Without the filter they would all reach the segmentation."""
    client = ObjectFinder(bus.session, fleet)
    info, image = client.camera_info(), client.depth_image()
    state = latest_joints(bus, fleet)
    config = load_config()
    finder = finder_core.ObjectFinder(load_object_catalogue(), config)
    robot = SelfFilter(load_robot(fleet), config.self_filter.margin)
    finder.find(point_cloud(image, info), 0, robot=lambda p: robot.robot_points(p, state))
    return finder.robot_points


def _top_hidden_share(bus: Bus, fleet: str, block: Pose) -> float:
    """The share of the block's top face that something nearer the camera (the arm) hides in
    the camera's image now: top-face points projected into the image, against the depth there."""
    client = ObjectFinder(bus.session, fleet)
    info, image = client.camera_info(), client.depth_image()
    depth = depth_array(image, info).astype(float) * info.depth_scale
    to_camera = np.linalg.inv(tf.from_pose(info.pose.pose))
    along, across = np.meshgrid(
        np.linspace(-0.45, 0.45, 40) * BLOCK_SIZE[0], np.linspace(-0.4, 0.4, 5) * BLOCK_SIZE[1]
    )
    top = np.stack(
        [along.ravel(), across.ravel(), np.full(along.size, BLOCK_SIZE[2] / 2), np.ones(along.size)]
    )
    q = to_camera @ tf.from_pose(block) @ top  # camera frame: z along the optical axis
    u = np.round(info.fx * q[0] / q[2] + info.cx).astype(int)
    v = np.round(info.fy * q[1] / q[2] + info.cy).astype(int)
    inside = (u >= 0) & (u < info.width) & (v >= 0) & (v < info.height)
    seen = depth[v[inside], u[inside]]
    hidden = (seen > 0) & (seen < q[2][inside] - 0.01)
    return float(hidden.mean()) if inside.any() else 0.0


def test_the_arm_reaching_down_near_a_block(fleet: tuple[Bus, str]) -> None:
    """The gripper 3 cm over a block and then 9 cm beside it, both in the camera's view: the
    finder reports exactly the block, within the single-block goals (2 mm, 1°); the arm's
    points do reach the segmentation and the self-filter removes them (so without it this
    scene is not the single block's). Over the block, the arm hides part of its top face from
    the camera (the scene "partly occluded by the arm": at its waiting pose neither arm is in
    the camera's line of sight to the table)."""
    bus, name = fleet
    sim = SimClient(bus.session, name)
    spawn(bus, name, "toy_block", "box", 0.62, -0.28, 0.4)
    block = sim.get_model_state("toy_block")
    kin = arm_kinematics(name)
    start = arm_joints(latest_joints(bus, name), name)
    current = start
    yaw = yaw_of(block)
    side = np.array([-math.sin(yaw), math.cos(yaw), 0.0])  # across the block
    try:
        for offset, lift in ((np.zeros(3), 0.03), (0.09 * side, 0.0)):
            target = tf.from_pose(block)
            target[:3, 3] += offset
            goal = kin.ik(gripper_target(tf.to_pose(target), name, lift + 0.1), np.asarray(current))
            down = kin.ik(gripper_target(tf.to_pose(target), name, lift), goal)
            move_joints(bus.session, name, current, [float(v) for v in goal], 2.0)
            move_joints(bus.session, name, [float(v) for v in goal], [float(v) for v in down], 1.0)
            current = [float(v) for v in down]
            reply = find(bus, name, 0)
            truth = sim.get_model_state("toy_block")
            assert reply["found_object_code"] == 1, reply["message"]
            assert [o["object_id"] for o in reply["objects"]] == [1000], reply["message"]
            distance, yaw_error = errors(reply, truth, math.pi)
            assert distance <= 0.002 and yaw_error <= 1.0, (offset, lift, distance, yaw_error)
            removed = _robot_points_seen(bus, name)
            assert removed > 300, removed  # the arm's points were in the segmentation
            if lift > 0:  # over the block, the arm hides part of its top from the camera
                hidden = _top_hidden_share(bus, name, truth)  # UR10 ~0.53, Baxter ~0.05
                assert 0.03 < hidden < 0.9, hidden
    finally:
        move_joints(bus.session, name, current, start, 2.0)


def test_what_the_gripper_holds_is_not_reported(fleet: tuple[Bus, str]) -> None:
    """A block grasped and lifted 5 cm, the self-filter on: not reported (only the can on the
    table is), and the arm's points were in the segmentation."""
    bus, name = fleet
    sim = SimClient(bus.session, name)
    spawn(bus, name, "toy_block", "box", 0.62, -0.28, 0.4)
    spawn(bus, name, "can", "cylinder", 0.55, 0.02, 0.0)
    helpers = [
        bus.service("services.params", name),
        bus.service("services.gripper", name, timeout=60),
    ]
    start = arm_joints(latest_joints(bus, name), name)
    current = start
    gripper = GripperClient(bus.session, name)
    try:
        block = sim.get_model_state("toy_block")
        current = place_at_block(bus.session, name, block, start)
        grasp = gripper.grasp()
        assert grasp.success and grasp.holding, grasp.message
        lifted = arm_kinematics(name).ik(gripper_target(block, name, 0.05), np.asarray(current))
        move_joints(bus.session, name, current, [float(v) for v in lifted], 1.0)
        current = [float(v) for v in lifted]
        assert sim.get_model_state("toy_block").position.z == pytest.approx(
            BLOCK_Z + 0.05, abs=0.01
        )
        reply = find(bus, name, 0)
        assert [o["object_id"] for o in reply["objects"]] == [1001], reply["message"]
        assert _robot_points_seen(bus, name) > 300
    finally:
        gripper.release()
        move_joints(bus.session, name, current, start, 2.0)
        remove(bus, name, "can")
        for helper in reversed(helpers):
            helper.stop()

"""The simulator's robot model (joints nothing drives fixed, rigidly joined links merged) is the
same robot: every URDF link's frame where the derived URDF puts it, the same free motion, and
links the depth camera can hide."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p
import pytest
from pybullet_utils.bullet_client import BulletClient

from robots.rigid_merge import FRAME_LINK_MASS, merge_rigid_links
from robots.spec import load_robot
from robots.urdf import (
    derived_urdf,
    derived_urdf_text,
    driven_joints,
    fix_undriven_joints,
    simulation_model,
)

ROBOTS = ["ur10", "baxter"]


@contextmanager
def _loaded(urdf: str, robot: str) -> Iterator[tuple[Any, int, dict[str, int]]]:
    """A DIRECT client with ``urdf`` loaded as the executor loads it; link indices by name."""
    spec = load_robot(robot)
    client = BulletClient(connection_mode=p.DIRECT)
    try:
        client.setGravity(0.0, 0.0, -9.81)
        client.setTimeStep(1.0 / 240.0)
        client.setPhysicsEngineParameter(solverResidualThreshold=1e-30)  # every iteration
        body = client.loadURDF(
            urdf,
            spec.base.xyz,
            client.getQuaternionFromEuler(spec.base.rpy),
            useFixedBase=True,
            flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER,
        )
        links = {client.getBodyInfo(body)[0].decode(): -1}
        for j in range(client.getNumJoints(body)):
            links[client.getJointInfo(body, j)[12].decode()] = j
        for element in ET.parse(urdf).getroot().findall("link"):  # as the executor's RobotBody
            index = links.get(element.get("name", ""), -1)
            if element.find("inertial") is None and index >= 0:
                client.changeDynamics(body, index, mass=FRAME_LINK_MASS)
        yield client, body, links
    finally:
        client.disconnect()


def _joint_indices(client: Any, body: int, names: list[str]) -> list[int]:
    by_name = {
        client.getJointInfo(body, j)[1].decode(): j for j in range(client.getNumJoints(body))
    }
    return [by_name[n] for n in names]


def _frame(client: Any, body: int, index: int) -> tuple[np.ndarray, np.ndarray]:
    if index < 0:
        position, orientation = client.getBasePositionAndOrientation(body)
        local = client.getDynamicsInfo(body, -1)[3:5]
        position, orientation = client.multiplyTransforms(
            position, orientation, *client.invertTransform(*local)
        )
    else:
        state = client.getLinkState(body, index, computeForwardKinematics=True)
        position, orientation = state[4], state[5]
    return np.array(position), np.array(orientation)


def _angle(a: Any, b: Any) -> float:
    """The rotation between quaternions ``a`` and ``b`` [rad] (PyBullet's link frames are in
    single precision, not quite of unit length)."""
    qa, qb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    cosine = abs(float(qa @ qb)) / float(np.linalg.norm(qa) * np.linalg.norm(qb))
    return 2.0 * float(np.arccos(min(1.0, cosine)))


@pytest.mark.parametrize("robot", ROBOTS)
def test_every_links_frame_is_where_the_urdf_puts_it(robot: str) -> None:
    """At random arm and finger joints, every link of the derived URDF (merged or not) has its
    frame within 1e-6 m / 1e-6 rad of the derived URDF's own, loaded as is (PyBullet reports
    link frames in single precision)."""
    spec, model = load_robot(robot), simulation_model(robot)
    driven = [*spec.arm.joints, *getattr(spec.gripper_hardware, "joints", [])]
    rng = np.random.default_rng(3)
    with (
        _loaded(str(derived_urdf(robot)), robot) as (c0, b0, links0),
        _loaded(str(model.urdf), robot) as (c1, b1, links1),
    ):
        assert len(links1) < len(links0)  # something was merged
        j0, j1 = _joint_indices(c0, b0, driven), _joint_indices(c1, b1, driven)
        for _ in range(5):
            q = rng.uniform(-1.0, 1.0, len(driven)) * 0.02 + rng.uniform(-1.0, 1.0, len(driven))
            q[len(spec.arm.joints) :] = 0.01  # the fingers' prismatic joints: a small travel
            for a, b, value in zip(j0, j1, q, strict=True):
                c0.resetJointState(b0, a, float(value))
                c1.resetJointState(b1, b, float(value))
            for name, index in links0.items():
                expected = _frame(c0, b0, index)
                if name in model.frames:
                    merged = model.frames[name]
                    base = _frame(c1, b1, links1[merged.link])
                    got = c1.multiplyTransforms(*base, merged.xyz, merged.quaternion)
                else:
                    got = _frame(c1, b1, links1[name])
                assert np.allclose(got[0], expected[0], atol=1e-6), name
                assert _angle(got[1], expected[1]) < 1e-6, name


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_arm_moves_as_it_does_with_the_links_apart(robot: str, tmp_path: Path) -> None:
    """The same motor commands move the arm the same with and without the links merged (every
    solver iteration run): 2 s toward a pose 0.3 rad away, the joints within 1e-5 rad of each
    other while they swing (PyBullet turns a merged link's full inertia tensor into principal
    axes numerically) and within 1e-7 rad at the end."""
    spec, model = load_robot(robot), simulation_model(robot)
    unmerged = ET.fromstring(derived_urdf_text(spec))
    fix_undriven_joints(unmerged, driven_joints(spec))
    unmerged_file = tmp_path / f"{robot}-unmerged.urdf"
    unmerged_file.write_text(ET.tostring(unmerged, encoding="unicode"))
    traces = []
    for urdf in (str(unmerged_file), str(model.urdf)):
        with _loaded(urdf, robot) as (client, body, _):
            joints = _joint_indices(client, body, list(spec.arm.joints))
            client.setJointMotorControlArray(
                body,
                joints,
                p.POSITION_CONTROL,
                targetPositions=[0.3] * len(joints),
                forces=list(spec.arm.motor_forces),
            )
            trace = []
            for step in range(480):
                client.stepSimulation()
                if step % 48 == 47:
                    trace.append([s[0] for s in client.getJointStates(body, joints)])
            traces.append(np.array(trace))
    assert np.abs(traces[0] - traces[1]).max() < 1e-5
    assert np.abs(traces[0][-1] - traces[1][-1]).max() < 1e-7
    assert np.abs(traces[0][-1] - 0.3).max() < 0.05  # it did move


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_model_keeps_what_the_executor_names_and_can_hide_every_link(robot: str) -> None:
    """The tool frame and the gripper's links are links of their own; nothing driven is fixed
    and nothing else moves; every link is one colour (the depth camera hides links by colour)."""
    spec, model = load_robot(robot), simulation_model(robot)
    with _loaded(str(model.urdf), robot) as (client, body, links):
        assert spec.arm.tool_link in links
        hardware = spec.gripper_hardware
        cup = getattr(hardware, "link", None)
        assert cup is None or cup in links
        urdf = ET.parse(derived_urdf(robot)).getroot()
        below = {
            j.find("child").get("link")  # type: ignore[union-attr]
            for j in urdf.findall("joint")
            if j.get("name") in getattr(hardware, "joints", [])
        }
        for joint in urdf.findall("joint"):  # (joints are listed parents first here)
            if joint.find("parent").get("link") in below:  # type: ignore[union-attr]
                below.add(joint.find("child").get("link"))  # type: ignore[union-attr]
        assert below <= set(links)  # the finger pads, as the URDF has them
        movable = {
            client.getJointInfo(body, j)[1].decode()
            for j in range(client.getNumJoints(body))
            if client.getJointInfo(body, j)[2] != p.JOINT_FIXED
        }
        assert movable == driven_joints(spec)
        colours: dict[int, tuple[float, ...]] = {}
        for shape in client.getVisualShapeData(body):
            assert colours.setdefault(shape[1], tuple(shape[7])) == tuple(shape[7])


def test_a_merge_combines_mass_centre_and_inertia_exactly() -> None:
    """Two 1 kg point-like boxes 0.2 m apart, one on a fixed joint turned 90°: one body of 2 kg
    centred between them, its inertia by the parallel-axis theorem."""
    robot = ET.fromstring(
        """<robot name="r">
        <link name="a"><inertial><origin xyz="0 0 0"/><mass value="1"/>
          <inertia ixx="0.01" iyy="0.02" izz="0.03" ixy="0" ixz="0" iyz="0"/></inertial></link>
        <link name="b"><inertial><origin xyz="0 0 0"/><mass value="1"/>
          <inertia ixx="0.01" iyy="0.02" izz="0.03" ixy="0" ixz="0" iyz="0"/></inertial>
          <collision><origin xyz="0.1 0 0"/><geometry><box size="1 1 1"/></geometry></collision>
        </link>
        <joint name="ab" type="fixed"><parent link="a"/><child link="b"/>
          <origin xyz="0.2 0 0" rpy="0 0 1.5707963267948966"/></joint>
        </robot>"""
    )
    frames = merge_rigid_links(robot)
    assert [link.get("name") for link in robot.findall("link")] == ["a"]
    assert robot.findall("joint") == []
    assert frames["b"].link == "a" and frames["b"].xyz == pytest.approx((0.2, 0.0, 0.0))
    inertial = robot.find("link/inertial")
    assert inertial is not None
    mass, centre = inertial.find("mass"), inertial.find("origin")
    assert mass is not None and centre is not None
    assert float(mass.get("value", "")) == pytest.approx(2.0)
    assert [float(v) for v in centre.get("xyz", "").split()] == pytest.approx([0.1, 0.0, 0.0])
    tensor = inertial.find("inertia")
    assert tensor is not None
    # b turned 90° about z: its ixx and iyy swap; each body 0.1 m off the common centre on x
    assert float(tensor.get("ixx", "")) == pytest.approx(0.01 + 0.02)
    assert float(tensor.get("iyy", "")) == pytest.approx(0.02 + 0.01 + 2 * 0.01)
    assert float(tensor.get("izz", "")) == pytest.approx(0.06 + 2 * 0.01)
    # b's collision box now sits in a's frame: 0.2 m along x, then 0.1 m along b's x (a's y)
    collision = robot.find("link/collision/origin")
    assert collision is not None
    assert [float(v) for v in collision.get("xyz", "").split()] == pytest.approx([0.2, 0.1, 0.0])


def test_links_of_two_colours_and_kept_links_stay_apart() -> None:
    """A red child of a grey parent, and a child named in ``keep``, are not merged."""
    robot = ET.fromstring(
        """<robot name="r">
        <link name="a"><visual><geometry><box size="1 1 1"/></geometry>
          <material name="grey"><color rgba=".2 .2 .2 1"/></material></visual></link>
        <link name="red"><visual><geometry><box size="1 1 1"/></geometry>
          <material name="red"><color rgba="1 0 0 1"/></material></visual></link>
        <link name="tool"/>
        <link name="frame"/>
        <joint name="j1" type="fixed"><parent link="a"/><child link="red"/></joint>
        <joint name="j2" type="fixed"><parent link="a"/><child link="tool"/></joint>
        <joint name="j3" type="fixed"><parent link="a"/><child link="frame"/></joint>
        </robot>"""
    )
    frames = merge_rigid_links(robot, keep={"tool"})
    assert sorted(link.get("name", "") for link in robot.findall("link")) == ["a", "red", "tool"]
    assert list(frames) == ["frame"]


def test_a_cached_model_is_the_model_a_merge_makes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The first start merges and keeps the model; a later one reads it back unchanged (and
    without the merge's scipy import)."""
    monkeypatch.setenv("GRABBER_CACHE_DIR", str(tmp_path))
    simulation_model.cache_clear()
    try:
        made = simulation_model("baxter")
        assert made.urdf.parent == tmp_path
        simulation_model.cache_clear()
        read = simulation_model("baxter")
    finally:
        simulation_model.cache_clear()
    assert read == made and read.frames == made.frames
    assert made.urdf.read_text() == derived_urdf_text(load_robot("baxter"), simulation=True)


def test_a_damaged_cached_model_is_made_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A frames file that does not decode (a disk that filled up, a hand edit) costs a merge,
    not a failed start."""
    monkeypatch.setenv("GRABBER_CACHE_DIR", str(tmp_path))
    simulation_model.cache_clear()
    try:
        made = simulation_model("ur10")
        made.urdf.with_suffix(".frames.json").write_text('{"tool0": ')
        simulation_model.cache_clear()
        again = simulation_model("ur10")
    finally:
        simulation_model.cache_clear()
    assert again == made

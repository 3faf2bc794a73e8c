"""The finder's robot self-filter without processes: link shapes against the robots' meshes, and
what it removes from a cloud."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from objectgrabber import transforms as tf
from robots.kinematics import LinkPoses, kinematic_urdf
from robots.link_shapes import link_shapes, surface_points
from robots.mesh_cache import read_triangles
from robots.spec import load_robot
from robots.urdf import derived_urdf_text
from schemas.trajectory import JointState
from services.object_finder.self_filter import SelfFilter, nearest_state

MARGIN = 0.02  # [m], as finder.toml


def _state(robot: str, q: list[float], stamp: float = 1.0) -> JointState:
    joints = load_robot(robot).arm.joints
    return JointState(stamp, list(joints), list(q), [0.0] * len(q))


def _mesh_surface(robot: str, state: JointState, spacing: float = 0.0) -> dict[str, np.ndarray]:
    """Every visual mesh's vertices (on the rendered surface) in system_ref_frame [m], by link;
    with ``spacing`` [m], points over its long triangles too."""
    spec = load_robot(robot)
    poses = LinkPoses(kinematic_urdf(spec))
    poses.update(state.stamp, state.name, state.position)
    placed = poses.all_poses()
    root = tf.from_rpy(spec.base.xyz, spec.base.rpy)  # system_ref_frame is world here
    surfaces = {}
    for link in ET.fromstring(derived_urdf_text(spec)).iter("link"):
        for visual in link.findall("visual"):
            mesh = visual.find("geometry/mesh")
            if mesh is None:
                continue
            origin = visual.find("origin")
            xyz = [
                float(v)
                for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()
            ]
            rpy = [
                float(v)
                for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()
            ]
            vertices, triangles = read_triangles(Path(mesh.get("filename", "")))
            if spacing > 0:
                vertices = surface_points(vertices, triangles, spacing)
            world = root @ placed[link.get("name", "")] @ tf.from_rpy(xyz, rpy)
            surfaces[link.get("name", "")] = vertices @ world[:3, :3].T + world[:3, 3]
    return surfaces


@pytest.mark.parametrize("robot", ["ur10", "baxter"])
def test_points_on_the_links_are_removed(robot: str) -> None:
    """Every vertex of every visual mesh (the surface the camera sees) at the waiting pose and
    at a random pose is within a shape; the vacuum cup's and the fingers' primitives too."""
    spec = load_robot(robot)
    robot_filter = SelfFilter(spec, MARGIN)
    rng = np.random.default_rng(18)
    poses = [
        spec.arm.waiting_pose,
        list(np.array(spec.arm.waiting_pose) + rng.uniform(-1, 1, len(spec.arm.joints))),
    ]
    for q in poses:
        state = _state(robot, q)
        surfaces = _mesh_surface(robot, state)
        assert len(surfaces) >= 7
        for link, points in surfaces.items():
            inside = robot_filter.robot_points(points, state)
            assert inside.all(), (link, int(np.count_nonzero(~inside)), len(points))


def test_points_5_cm_off_the_cup_are_kept() -> None:
    """The UR10's cup face pointing down over the table: points on its face and rim are the
    robot's, 1 cm out from its rim too (the margin); points around the tool 5 cm or more from
    every link's surface (its meshes sampled every 5 mm, and the cup) are not."""
    spec = load_robot("ur10")
    state = _state("ur10", [1.57, -1.2, -1.9, -1.6, 1.57, 0.0])
    poses = LinkPoses(kinematic_urdf(spec))
    poses.update(state.stamp, state.name, state.position)
    cup = tf.from_rpy(spec.base.xyz, spec.base.rpy) @ poses.all_poses()["vacuum_cup"]
    assert cup[2, 2] < -0.99  # the cup's axis points down
    angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.column_stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)])

    def at(local: np.ndarray) -> np.ndarray:
        return local @ cup[:3, :3].T + cup[:3, 3]

    face = at(np.vstack([0.03 * ring + [0, 0, 0.01], [[0.0, 0.0, 0.01]]]))  # the face z = +0.01
    robot_filter = SelfFilter(spec, MARGIN)
    assert robot_filter.robot_points(face, state).all()
    assert robot_filter.robot_points(at(0.04 * ring), state).all()  # the rim
    assert robot_filter.robot_points(at(0.05 * ring), state).all()  # 1 cm out
    # around the tool: a grid of points, those 5 cm or more from the robot's surface
    from scipy.spatial import cKDTree

    u = np.linspace(-0.2, 0.2, 21)
    offsets = np.stack(np.meshgrid(u, u, u), axis=-1).reshape(-1, 3)
    grid = at(offsets + np.array([0.0, 0.0, 0.05]))
    meshes = _mesh_surface("ur10", state, 0.005)
    cup_surface = [face, at(0.04 * ring), at(0.04 * ring + np.array([0.0, 0.0, 0.01]))]
    surface = np.vstack([*meshes.values(), *cup_surface])
    far = cKDTree(surface).query(grid)[0] >= 0.05
    assert far.sum() > 1000
    assert not robot_filter.robot_points(grid[far], state).any()


def test_the_shapes_are_cached() -> None:
    spec = load_robot("ur10")
    first = link_shapes(spec)
    assert link_shapes(spec) == first
    assert {s.link for s in first} >= {"upper_arm_link", "forearm_link", "vacuum_cup", "pedestal"}


def test_the_joint_state_nearest_the_image() -> None:
    states = [_state("ur10", [0.0] * 6, t) for t in (1.0, 1.1, 1.2, 0.1, 0.2)]
    nearest = nearest_state(states, 1.15)
    # the clock went back (a reset) after 1.2: only 0.1 and 0.2 are the world's current states
    assert nearest is not None and nearest.stamp == 0.2
    nearest = nearest_state(states[:3], 1.12)
    assert nearest is not None and nearest.stamp == 1.1
    nearest = nearest_state(states[:3], 9.0)  # at rest, published rarely: the newest
    assert nearest is not None and nearest.stamp == 1.2
    assert nearest_state([], 1.0) is None

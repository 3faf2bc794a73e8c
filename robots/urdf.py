"""Derived URDFs: the packaged URDF with absolute mesh paths plus the robot's extra links.

The packaged model comes from the ``example-robot-data`` distribution (found through the installed
package, never a machine path). Derived files are written once into a cache folder keyed by the
content, so every service of a fleet loads the same file. Visual meshes in a slow format
(COLLADA) are replaced by their cached binary-STL copies (:mod:`robots.mesh_cache`).
"""

from __future__ import annotations

import hashlib
import logging
import os
import xml.etree.ElementTree as ET
from functools import cache
from importlib import metadata
from pathlib import Path

import msgspec

from robots.cache import cache_root
from robots.mesh_cache import fast_mesh
from robots.rigid_merge import FrameInLink, merge_rigid_links
from robots.spec import (
    BoxGeometry,
    CollisionOverride,
    CylinderGeometry,
    ExtraLink,
    RobotSpec,
    RobotSpecError,
)

_PACKAGE_PREFIX = "package://example-robot-data/"

log = logging.getLogger(__name__)


@cache
def example_robot_data_share() -> Path:
    """The installed ``share/example-robot-data`` folder of the example-robot-data package."""
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError as exc:
        raise RobotSpecError("the example-robot-data package is not installed") from exc
    marker = ("share", "example-robot-data")
    for entry in dist.files or []:
        parts = Path(str(entry)).parts
        for idx in range(len(parts) - 1):
            if parts[idx : idx + 2] == marker:
                return Path(str(dist.locate_file(Path(*parts[: idx + 2])))).resolve()
    raise RobotSpecError("example-robot-data is installed but has no share/example-robot-data")


def source_urdf(spec: RobotSpec) -> Path:
    """The packaged URDF file the robot is derived from."""
    path = example_robot_data_share() / spec.urdf.source
    if not path.is_file():
        raise RobotSpecError(f"{spec.name}: URDF {spec.urdf.source} not found in {path.parent}")
    return path


def _fmt(values: tuple[float, ...] | list[float]) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def _geometry_element(geo: BoxGeometry | CylinderGeometry) -> ET.Element:
    geometry = ET.Element("geometry")
    if isinstance(geo, BoxGeometry):
        ET.SubElement(geometry, "box", size=_fmt(geo.size))
    else:
        ET.SubElement(
            geometry,
            "cylinder",
            radius=f"{geo.radius:.9g}",
            length=f"{geo.length:.9g}",
        )
    return geometry


def _add_link(robot: ET.Element, link: ExtraLink) -> None:
    element = ET.SubElement(robot, "link", name=link.name)
    if link.geometry is not None:
        visual = ET.SubElement(element, "visual")
        visual.append(_geometry_element(link.geometry))
        material = ET.SubElement(visual, "material", name=f"{link.name}_material")
        ET.SubElement(material, "color", rgba=_fmt(link.color))
        collision = ET.SubElement(element, "collision")
        collision.append(_geometry_element(link.geometry))
    if link.mass > 0:
        inertial = ET.SubElement(element, "inertial")
        ET.SubElement(inertial, "mass", value=f"{link.mass:.9g}")
        ET.SubElement(
            inertial, "inertia", ixx="1e-4", iyy="1e-4", izz="1e-4", ixy="0", ixz="0", iyz="0"
        )
    joint = ET.SubElement(robot, "joint", name=f"{link.name}_fixed_joint", type="fixed")
    ET.SubElement(joint, "parent", link=link.parent)
    ET.SubElement(joint, "child", link=link.name)
    ET.SubElement(joint, "origin", xyz=_fmt(link.xyz), rpy=_fmt(link.rpy))


def _override_collision(robot: ET.Element, override: CollisionOverride, spec_name: str) -> None:
    for element in robot.iter("link"):
        if element.get("name") == override.link:
            for old in element.findall("collision"):
                element.remove(old)
            collision = ET.SubElement(element, "collision")
            ET.SubElement(collision, "origin", xyz=_fmt(override.xyz), rpy=_fmt(override.rpy))
            collision.append(_geometry_element(override.geometry))
            return
    raise RobotSpecError(f"{spec_name}: collision override for unknown link {override.link!r}")


def driven_joints(spec: RobotSpec) -> set[str]:
    """The joints something commands: the arm's and the gripper hardware's."""
    return set(spec.arm.joints) | set(getattr(spec.gripper_hardware, "joints", []))


def fix_undriven_joints(robot: ET.Element, driven: set[str]) -> None:
    """Make every movable joint outside ``driven`` a fixed joint at its zero position.

    Such a joint (Baxter's other arm and gripper, its head pan) only ever stands where the
    model starts; a fixed base does not couple its branch to the driven arm's, so the driven
    arm's motion is the same, and the simulation no longer pays a motor row per held joint in
    every solver iteration (Baxter's physics step about twice as fast, docs/performance.md)."""
    for joint in robot.findall("joint"):  # (not a <transmission>'s joints)
        if joint.get("type") != "fixed" and joint.get("name") not in driven:
            joint.set("type", "fixed")
            for tag in ("axis", "limit", "dynamics", "mimic", "safety_controller", "calibration"):
                for element in joint.findall(tag):
                    joint.remove(element)


def _gripper_links(robot: ET.Element, spec: RobotSpec) -> set[str]:
    """The tool frame and the gripper hardware's links (its cup, or the links at and below its
    finger joints): what the simulator's model keeps exactly as the URDF has it."""
    found = {spec.arm.tool_link}
    link = getattr(spec.gripper_hardware, "link", None)
    if link is not None:
        found.add(link)
    children: dict[str, list[str]] = {}
    todo = []
    for joint in robot.findall("joint"):
        parent, child = joint.find("parent"), joint.find("child")
        if parent is None or child is None:
            continue
        children.setdefault(parent.get("link", ""), []).append(child.get("link", ""))
        if joint.get("name") in getattr(spec.gripper_hardware, "joints", []):
            todo.append(child.get("link", ""))
    while todo:
        name = todo.pop()
        found.add(name)
        todo += children.get(name, [])
    return found


def _derived_tree(spec: RobotSpec, visuals: bool) -> ET.Element:
    """The derived URDF's root element (see :func:`derived_urdf_text`)."""
    share = example_robot_data_share()
    tree = ET.parse(source_urdf(spec))
    robot = tree.getroot()
    for mesh in robot.iter("mesh"):
        filename = mesh.get("filename", "")
        if filename.startswith(_PACKAGE_PREFIX):
            mesh.set("filename", str(share / filename[len(_PACKAGE_PREFIX) :]))
    for override in spec.collision_overrides:
        _override_collision(robot, override, spec.name)
    names = {link.get("name") for link in robot.iter("link")}
    for extra in spec.extra_links:
        if extra.parent not in names:
            raise RobotSpecError(
                f"{spec.name}: extra link {extra.name!r} has unknown parent {extra.parent!r}"
            )
        _add_link(robot, extra)
        names.add(extra.name)
    for link in robot.iter("link"):
        for visual in link.findall("visual"):
            if not visuals:
                link.remove(visual)
                continue
            for mesh in visual.iter("mesh"):
                mesh.set("filename", str(fast_mesh(Path(mesh.get("filename", "")))))
    return robot


def _to_simulation_model(robot: ET.Element, spec: RobotSpec) -> dict[str, FrameInLink]:
    """Turn a derived URDF into the simulator's model, in place (see
    :func:`derived_urdf_text`); where each merged link's frame went."""
    fix_undriven_joints(robot, driven_joints(spec))
    return merge_rigid_links(robot, keep=_gripper_links(robot, spec))


def derived_urdf_text(spec: RobotSpec, visuals: bool = True, simulation: bool = False) -> str:
    """The derived URDF as text: absolute mesh paths, the spec's collision overrides and its
    extra links; without any ``<visual>`` when ``visuals`` is false (for a process that never
    renders), else with fast-loading copies of slow visual meshes (:func:`fast_mesh`).

    With ``simulation``, the simulator's model: every joint that nothing drives fixed at zero
    (:func:`fix_undriven_joints`), then every rigidly joined pair of links merged into one
    (:func:`robots.rigid_merge.merge_rigid_links`; the tool frame and the gripper's links
    kept). The same motion at a fraction of the cost (Baxter: 58 links and 19 movable joints
    to 27 links and 9 movable joints)."""
    robot = _derived_tree(spec, visuals)
    if simulation:
        _to_simulation_model(robot, spec)
    return ET.tostring(robot, encoding="unicode")


class SimulationModel(msgspec.Struct, frozen=True):
    """The simulator's URDF of a robot and where its merged links' frames are."""

    urdf: Path
    frames: dict[str, FrameInLink]


#: Bump when the simulator's model is derived differently from the same derived URDF: the
#: cached models are keyed by the derived URDF's content and this.
SIMULATION_MODEL_VERSION = 1


@cache
def simulation_model(spec_name: str) -> SimulationModel:
    """The simulator's model of robot ``spec_name`` (see :func:`derived_urdf_text`), made once
    per content and kept in the cache folder: its URDF and, beside it, where the merged links'
    frames are. A cached model is read back without merging again (which imports scipy, 0.4 s
    of an executor's start)."""
    from robots.spec import load_robot

    spec = load_robot(spec_name)
    robot = _derived_tree(spec, visuals=True)
    source = ET.tostring(robot, encoding="unicode")
    key = hashlib.sha256(f"{SIMULATION_MODEL_VERSION}\n{source}".encode()).hexdigest()[:12]
    urdf = cache_root() / f"{spec_name}-simulation-{key}.urdf"
    frames_file = urdf.with_suffix(".frames.json")
    if urdf.exists() and frames_file.exists():
        try:
            frames = msgspec.json.decode(frames_file.read_bytes(), type=dict[str, FrameInLink])
        except msgspec.DecodeError as exc:  # damaged (it is written whole): made again below
            log.warning(
                "%s does not decode (%s): deriving the simulator's model again", frames_file, exc
            )
        else:
            return SimulationModel(urdf, frames)
    frames = _to_simulation_model(robot, spec)
    _write_once(frames_file, msgspec.json.encode(frames))
    _write_once(urdf, ET.tostring(robot, encoding="unicode").encode())
    return SimulationModel(urdf, frames)


@cache
def derived_urdf(spec_name: str, visuals: bool = True) -> Path:
    """Write (once) and return the derived URDF of robot ``spec_name`` (without visual
    geometry unless ``visuals``: see :func:`derived_urdf_text`)."""
    from robots.spec import load_robot

    text = derived_urdf_text(load_robot(spec_name), visuals)
    return _written(spec_name, "" if visuals else "-collision", text)


def _written(spec_name: str, kind: str, text: str) -> Path:
    """The cached file of a derived URDF ``text`` (written once, named by its content)."""
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    path = cache_root() / f"{spec_name}{kind}-{digest}.urdf"
    if not path.exists():
        _write_once(path, text.encode())
    return path


def _write_once(path: Path, content: bytes) -> None:
    """Write ``path`` whole or not at all (another process may write the same file at once)."""
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_bytes(content)
    tmp.replace(path)

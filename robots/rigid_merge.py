"""Rigidly joined URDF links merged into one link each: the simulator's cheaper robot model.

A physics engine pays for every link of a multibody in every constraint row of every solver
iteration, whether or not the link can move: Baxter's URDF has 58 links, of which 9 move once
the joints nothing drives are fixed (:func:`robots.urdf.derived_urdf_text`). A child joined to
its parent by a fixed joint is one rigid body with it, so this module moves the child's visuals
and collisions into the parent (their origins composed), combines the two inertias exactly
(masses, centre of mass, the parallel-axis theorem), re-parents the child's own children and
drops the child. The merged model moves as the original does: within 1e-5 rad while an arm
swings (PyBullet diagonalises a merged inertia numerically), tests/test_rigid_merge.py.

Merging is refused where it would change more than the cost:

* a link in ``keep`` (the tool frame, the gripper hardware's links: their contacts, constraints
  and frames stay exactly as they were) is neither merged nor merged into;
* two links whose visuals differ in colour stay apart: PyBullet colours a link's shapes all at
  once, and the depth camera hides and restores a link's colour (a merged link of several
  colours could not be restored).

Every merged link's name maps to where its frame now is: a surviving link and the merged
frame's pose in it (:class:`FrameInLink`), so a pose query by the original name still works.
"""

from __future__ import annotations

import warnings
import xml.etree.ElementTree as ET
from collections.abc import Collection
from typing import TYPE_CHECKING

import msgspec
import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:  # scipy is imported by a merge only: the executor reads a cached model
    from scipy.spatial.transform import Rotation

#: Mass [kg] and inertia diagonal [kg m²] of a link without ``<inertial>`` (a pure frame):
#: PyBullet would give it 1 kg; the executor gives it this (and so does a merge).
FRAME_LINK_MASS = 1e-3
FRAME_LINK_INERTIA = 1e-7


class FrameInLink(msgspec.Struct, frozen=True):
    """Where the frame of a merged URDF link is: ``link``'s frame times this pose [m, quaternion
    x y z w]."""

    link: str
    xyz: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]


class _Transform:
    """A rigid transform: translation [m] and rotation."""

    def __init__(self, xyz: NDArray[np.float64], rotation: Rotation) -> None:
        self.xyz = xyz
        self.rotation = rotation

    def __mul__(self, other: _Transform) -> _Transform:
        return _Transform(self.xyz + self.rotation.apply(other.xyz), self.rotation * other.rotation)


def _origin(element: ET.Element) -> _Transform:
    from scipy.spatial.transform import Rotation

    origin = element.find("origin")
    xyz = origin.get("xyz", "0 0 0") if origin is not None else "0 0 0"
    rpy = origin.get("rpy", "0 0 0") if origin is not None else "0 0 0"
    return _Transform(
        np.array([float(v) for v in xyz.split()]),
        Rotation.from_euler("xyz", [float(v) for v in rpy.split()]),
    )


def _numbers(values: NDArray[np.float64] | list[float]) -> str:
    return " ".join(repr(float(v)) for v in values)


def _set_origin(element: ET.Element, transform: _Transform) -> None:
    origin = element.find("origin")
    if origin is None:
        origin = ET.Element("origin")
        element.insert(0, origin)
    with warnings.catch_warnings():  # at ±90° pitch the angles are not unique, the rotation is
        warnings.simplefilter("ignore", UserWarning)
        rpy = transform.rotation.as_euler("xyz")
    origin.set("xyz", _numbers(transform.xyz))
    origin.set("rpy", _numbers(rpy))


def _inertia(link: ET.Element) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """Mass [kg], centre of mass [m] and inertia about it [kg m²], both in the link's frame."""
    inertial = link.find("inertial")
    if inertial is None:
        return FRAME_LINK_MASS, np.zeros(3), np.eye(3) * FRAME_LINK_INERTIA
    mass_element, tensor = inertial.find("mass"), inertial.find("inertia")
    mass = float(mass_element.get("value", "0")) if mass_element is not None else 0.0
    at = _origin(inertial)

    def entry(name: str) -> float:
        return float(tensor.get(name, "0")) if tensor is not None else 0.0

    matrix = np.array(
        [
            [entry("ixx"), entry("ixy"), entry("ixz")],
            [entry("ixy"), entry("iyy"), entry("iyz")],
            [entry("ixz"), entry("iyz"), entry("izz")],
        ]
    )
    turn = at.rotation.as_matrix()
    return mass, at.xyz, turn @ matrix @ turn.T


def _combined(
    parts: list[tuple[float, NDArray[np.float64], NDArray[np.float64]]],
) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """One rigid body's mass, centre of mass and inertia about it from its parts' (one frame)."""
    mass = sum(m for m, _, _ in parts)
    if mass <= 0.0:  # massless parts (URDF mass 0): nothing to weigh the centre with
        return 0.0, np.zeros(3), sum((t for _, _, t in parts), np.zeros((3, 3)))
    centre = sum((m * c for m, c, _ in parts), np.zeros(3)) / mass
    inertia = np.zeros((3, 3))
    for m, c, tensor in parts:
        d = c - centre
        inertia += tensor + m * (float(d @ d) * np.eye(3) - np.outer(d, d))
    return mass, centre, inertia


def _set_inertia(
    link: ET.Element, mass: float, centre: NDArray[np.float64], inertia: NDArray[np.float64]
) -> None:
    for old in link.findall("inertial"):
        link.remove(old)
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz=_numbers(centre), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=repr(float(mass)))
    ET.SubElement(
        inertial,
        "inertia",
        ixx=repr(float(inertia[0, 0])),
        iyy=repr(float(inertia[1, 1])),
        izz=repr(float(inertia[2, 2])),
        ixy=repr(float(inertia[0, 1])),
        ixz=repr(float(inertia[0, 2])),
        iyz=repr(float(inertia[1, 2])),
    )


def _colours(link: ET.Element, named: dict[str, str]) -> set[str | None]:
    """The colours of ``link``'s visuals (``None``: no material, the renderer's default)."""
    found: set[str | None] = set()
    for visual in link.findall("visual"):
        material = visual.find("material")
        colour = material.find("color") if material is not None else None
        if material is None:
            found.add(None)
        elif colour is not None and colour.get("rgba"):
            found.add(" ".join(colour.get("rgba", "").split()))
        else:
            found.add(named.get(material.get("name", ""), material.get("name", "")))
    return found


def merge_rigid_links(robot: ET.Element, keep: Collection[str] = ()) -> dict[str, FrameInLink]:
    """Merge every child joined by a fixed joint into its parent, in place (see the module's
    docstring for what is refused); returns where each merged link's frame now is."""
    named = {
        material.get("name", ""): " ".join(colour.get("rgba", "").split())
        for material in robot.iter("material")
        if (colour := material.find("color")) is not None and colour.get("rgba")
    }
    links = {link.get("name", ""): link for link in robot.findall("link")}
    merged: dict[str, tuple[str, _Transform]] = {}
    progress = True
    while progress:
        progress = False
        for joint in robot.findall("joint"):
            parent_element, child_element = joint.find("parent"), joint.find("child")
            if joint.get("type") != "fixed" or parent_element is None or child_element is None:
                continue
            parent, child = parent_element.get("link", ""), child_element.get("link", "")
            if parent in keep or child in keep:
                continue
            colours = _colours(links[child], named)
            if colours and len(colours | _colours(links[parent], named)) > 1:
                continue
            _merge(robot, joint, links[parent], links[child], merged)
            del links[child]
            progress = True
    frames = {}
    for name, (link, pose) in merged.items():
        x, y, z, w = pose.rotation.as_quat()
        frames[name] = FrameInLink(
            link=link,
            xyz=(float(pose.xyz[0]), float(pose.xyz[1]), float(pose.xyz[2])),
            quaternion=(float(x), float(y), float(z), float(w)),
        )
    return frames


def _merge(
    robot: ET.Element,
    joint: ET.Element,
    parent: ET.Element,
    child: ET.Element,
    merged: dict[str, tuple[str, _Transform]],
) -> None:
    """Move ``child`` into ``parent`` (``joint`` joins them); update the frames merged so far."""
    parent_name, child_name = parent.get("name", ""), child.get("name", "")
    offset = _origin(joint)
    for tag in ("visual", "collision"):
        for element in child.findall(tag):
            _set_origin(element, offset * _origin(element))
            child.remove(element)
            parent.append(element)
    parent_mass, parent_centre, parent_inertia = _inertia(parent)
    child_mass, child_centre, child_inertia = _inertia(child)
    turn = offset.rotation.as_matrix()
    _set_inertia(
        parent,
        *_combined(
            [
                (parent_mass, parent_centre, parent_inertia),
                (
                    child_mass,
                    offset.xyz + offset.rotation.apply(child_centre),
                    turn @ child_inertia @ turn.T,
                ),
            ]
        ),
    )
    for other in robot.findall("joint"):
        other_parent = other.find("parent")
        if (
            other is not joint
            and other_parent is not None
            and other_parent.get("link") == child_name
        ):
            _set_origin(other, offset * _origin(other))
            other_parent.set("link", parent_name)
    for name, (link, pose) in list(merged.items()):
        if link == child_name:
            merged[name] = (parent_name, offset * pose)
    merged[child_name] = (parent_name, offset)
    robot.remove(joint)
    robot.remove(child)

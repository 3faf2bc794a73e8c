"""The robot as drawn: its URDF visuals and its forward kinematics from joint positions.

Visuals (meshes, boxes, cylinders, spheres with their colours) come from the robot's derived URDF
(absolute mesh paths, extra links such as the UR10's pedestal and vacuum cup). Link poses come
from pinocchio's kinematic model of the same URDF; only the kinematic tree is built, no meshes
are parsed here (the browser parses them), so loading takes milliseconds. Joints that the joint
states do not name stay at zero, as in the simulator.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import pinocchio as pin

from objectgrabber import transforms as tf
from objectgrabber.transforms import Matrix
from objectgrabber.viewer.errors import ViewerModelError
from robots.spec import RobotSpec

#: Colour of links whose URDF visuals have no material and whose robot names none (RGBA).
DEFAULT_LINK_COLOUR = (0.7, 0.7, 0.7, 1.0)

ShapeKind = Literal["mesh", "box", "cylinder", "sphere"]


@dataclass(frozen=True)
class Visual:
    """One visual of a link: its pose in the link frame (mesh scale folded in) and shape.

    ``size`` is [x, y, z] m for a box, (radius, length) m for a cylinder, (radius,) m for a
    sphere and empty for a mesh (``mesh`` is then its file).
    """

    link: str
    origin: Matrix
    shape: ShapeKind
    size: tuple[float, ...]
    rgba: tuple[float, float, float, float]
    mesh: Path | None = None


def _floats(text: str | None, count: int, default: float, what: str) -> list[float]:
    if not text:
        return [default] * count
    try:
        values = [float(v) for v in text.split()]
    except ValueError as exc:
        raise ViewerModelError(f"{what}: expected {count} numbers, got {text!r}") from exc
    if len(values) == 1 and count == 3:
        values = values * 3
    if len(values) != count:
        raise ViewerModelError(f"{what}: expected {count} numbers, got {text!r}")
    return values


def _material_colours(robot: ET.Element) -> dict[str, tuple[float, float, float, float]]:
    colours = {}
    for mat in robot.findall("material"):
        colour = mat.find("color")
        if colour is not None and mat.get("name"):
            r, g, b, a = _floats(colour.get("rgba"), 4, 1.0, f"material {mat.get('name')}")
            colours[str(mat.get("name"))] = (r, g, b, a)
    return colours


def _visual_colour(
    visual: ET.Element,
    named: dict[str, tuple[float, float, float, float]],
    fallback: tuple[float, float, float, float],
) -> tuple[float, float, float, float]:
    mat = visual.find("material")
    if mat is None:
        return fallback
    colour = mat.find("color")
    if colour is not None:
        r, g, b, a = _floats(colour.get("rgba"), 4, 1.0, f"material {mat.get('name')}")
        return (r, g, b, a)
    return named.get(mat.get("name", ""), fallback)


def parse_visuals(urdf: Path, plain_colour: Sequence[float]) -> list[Visual]:
    """Every ``<visual>`` of the URDF; ``plain_colour`` (RGBA) for those without a material."""
    try:
        robot = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ViewerModelError(f"URDF {urdf}: {exc}") from exc
    named = _material_colours(robot)
    r, g, b, a = (float(c) for c in plain_colour)
    fallback = (r, g, b, a)
    visuals = []
    for link in robot.iter("link"):
        name = link.get("name", "")
        for visual in link.findall("visual"):
            where = f"URDF {urdf.name}, link {name}"
            origin_el = visual.find("origin")
            xyz = _floats(origin_el.get("xyz") if origin_el is not None else None, 3, 0.0, where)
            rpy = _floats(origin_el.get("rpy") if origin_el is not None else None, 3, 0.0, where)
            origin = tf.from_rpy(xyz, rpy)
            colour = _visual_colour(visual, named, fallback)
            geometry = visual.find("geometry")
            shape = geometry[0] if geometry is not None and len(geometry) else None
            if shape is None:
                continue
            if shape.tag == "mesh":
                scale = _floats(shape.get("scale"), 3, 1.0, where)
                scaled = origin @ np.diag([*scale, 1.0])
                path = Path(shape.get("filename", ""))
                visuals.append(Visual(name, scaled, "mesh", (), colour, path))
            elif shape.tag == "box":
                size = tuple(_floats(shape.get("size"), 3, 0.0, where))
                visuals.append(Visual(name, origin, "box", size, colour))
            elif shape.tag == "cylinder":
                radius = _floats(shape.get("radius"), 1, 0.0, where)[0]
                length = _floats(shape.get("length"), 1, 0.0, where)[0]
                visuals.append(Visual(name, origin, "cylinder", (radius, length), colour))
            elif shape.tag == "sphere":
                radius = _floats(shape.get("radius"), 1, 0.0, where)[0]
                visuals.append(Visual(name, origin, "sphere", (radius,), colour))
    return visuals


class RobotModel:
    """Visuals and forward kinematics of one robot placed at its base pose in ``world``."""

    def __init__(self, spec: RobotSpec, urdf: Path) -> None:
        self.spec = spec
        self.urdf = urdf
        self.visuals = parse_visuals(urdf, spec.render.link_color or DEFAULT_LINK_COLOUR)
        try:
            self._model = pin.buildModelFromUrdf(str(urdf))
        except (RuntimeError, ValueError) as exc:
            raise ViewerModelError(f"URDF {urdf}: pinocchio cannot load it: {exc}") from exc
        self._data = self._model.createData()
        self._base = tf.from_rpy(spec.base.xyz, spec.base.rpy)
        self._q = pin.neutral(self._model)
        self._slots: dict[str, tuple[int, int]] = {}
        for jid in range(1, self._model.njoints):
            joint = self._model.joints[jid]
            self._slots[self._model.names[jid]] = (int(joint.idx_q), int(joint.nq))
        self.links = sorted({v.link for v in self.visuals} | {spec.arm.tool_link})
        self._frame_ids = {}
        for link in self.links:
            if not self._model.existFrame(link):
                raise ViewerModelError(f"URDF {urdf}: no link {link!r}")
            self._frame_ids[link] = self._model.getFrameId(link)

    @property
    def joint_names(self) -> list[str]:
        """The URDF's movable joints."""
        return list(self._slots)

    def set_joints(self, names: Sequence[str], positions: Sequence[float]) -> int:
        """Set the named joints [rad or m]; unknown names are skipped; returns how many were set."""
        count = 0
        for name, value in zip(names, positions, strict=False):
            slot = self._slots.get(name)
            if slot is None:
                continue
            idx, nq = slot
            if nq == 1:
                self._q[idx] = value
            elif nq == 2:  # a continuous joint: (cos, sin)
                self._q[idx : idx + 2] = (np.cos(value), np.sin(value))
            else:
                continue
            count += 1
        return count

    def link_poses(self) -> dict[str, Matrix]:
        """The pose of every drawn link (and the tool link) in ``world`` for the joints set."""
        pin.framesForwardKinematics(self._model, self._data, self._q)
        return {
            link: self._base @ self._data.oMf[fid].homogeneous
            for link, fid in self._frame_ids.items()
        }

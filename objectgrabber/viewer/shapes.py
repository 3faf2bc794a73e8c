"""meshcat scene objects for the shapes the viewer draws: boxes, cylinders, meshes, frame axes.

Sizes are in metres. Colours are RGBA in [0, 1]; an alpha below 1 makes the material
transparent. Cylinders stand along their own z axis (three.js puts them along y).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import meshcat.geometry as mg
import numpy as np

from objectgrabber.viewer.errors import ViewerModelError

#: RGBA colours [0-1] of the x, y and z axes of a drawn frame.
AXIS_COLOURS = ((0.9, 0.1, 0.1, 1.0), (0.1, 0.75, 0.1, 1.0), (0.1, 0.25, 0.95, 1.0))

#: Mesh formats meshcat's browser client parses.
MESH_FORMATS = {".dae": "dae", ".stl": "stl", ".obj": "obj"}


def hex_colour(rgba: Sequence[float]) -> int:
    """An RGB colour in [0, 1] as the 0xRRGGBB integer three.js wants."""
    r, g, b = (min(255, max(0, round(float(c) * 255))) for c in rgba[:3])
    return (r << 16) | (g << 8) | b


def material(rgba: Sequence[float]) -> mg.MeshPhongMaterial:
    """A lit (Phong) material of colour ``rgba``."""
    alpha = float(rgba[3]) if len(rgba) > 3 else 1.0
    return mg.MeshPhongMaterial(color=hex_colour(rgba), opacity=alpha, reflectivity=0.3)


class _ZCylinder(mg.Cylinder):  # type: ignore[misc]
    """meshcat's cylinder turned from three.js's y axis onto z."""

    def intrinsic_transform(self) -> Any:
        turn = np.eye(4)
        turn[1:3, 1:3] = [[0.0, -1.0], [1.0, 0.0]]
        return turn


def box(size: Sequence[float], rgba: Sequence[float]) -> mg.Mesh:
    """A box of ``size`` [x, y, z] m centred on its frame."""
    return mg.Mesh(mg.Box([float(s) for s in size]), material(rgba))


def cylinder(radius: float, length: float, rgba: Sequence[float]) -> mg.Mesh:
    """A cylinder of ``radius`` and ``length`` [m] along z, centred on its frame."""
    return mg.Mesh(_ZCylinder(float(length), float(radius)), material(rgba))


def sphere(radius: float, rgba: Sequence[float]) -> mg.Mesh:
    """A sphere of ``radius`` [m]."""
    return mg.Mesh(mg.Sphere(float(radius)), material(rgba))


def mesh_file(path: Path, rgba: Sequence[float]) -> mg.Mesh:
    """A mesh read from ``path`` (COLLADA, STL or OBJ), parsed by the browser, in one colour."""
    fmt = MESH_FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise ViewerModelError(
            f"mesh {path}: format {path.suffix!r} is not drawable; expected one of "
            f"{', '.join(MESH_FORMATS)}"
        )
    try:
        if fmt == "stl":
            geometry = mg.StlMeshGeometry.from_file(str(path))
        else:
            geometry = mg.MeshGeometry(path.read_text(errors="replace"), fmt)
    except OSError as exc:
        raise ViewerModelError(f"mesh {path}: {exc}") from exc
    return mg.Mesh(geometry, material(rgba))


def axis_boxes(length: float) -> list[tuple[str, mg.Mesh, np.ndarray]]:
    """A frame drawn as three thin boxes (x red, y green, z blue) of ``length`` [m].

    Returns ``(name, object, pose in the frame)`` for each axis.
    """
    thickness = max(length / 15.0, 0.002)
    axes = []
    for index, (name, rgba) in enumerate(zip("xyz", AXIS_COLOURS, strict=True)):
        size = [thickness, thickness, thickness]
        size[index] = length
        pose = np.eye(4)
        pose[index, 3] = length / 2.0
        axes.append((name, box(size, rgba), pose))
    return axes

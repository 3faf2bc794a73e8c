"""Scene objects in the three.js JSON format that meshcat's browser client loads.

Each function returns one object description (``{"metadata", "geometries", "materials",
"object"}``, three.js's ObjectLoader format 4.5, as meshcat's own Python package lowers it) ready
for :meth:`~objectgrabber.viewer.scene.Scene.set_object`. Sizes are in metres; colours are RGBA
in [0, 1] (an alpha below 1 makes the material transparent). Cylinders stand along their own z
axis (three.js puts them along y). Triangle meshes travel as binary typed arrays (msgpack
extension types 0x16 Uint32Array and 0x17 Float32Array, which meshcat's client decodes).

Building these here rather than with meshcat's Python package keeps its import (which pulls in
IPython, ZeroMQ and Tornado's ZMQ bridge, ~0.6 s) out of the viewer's start-up.
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
from numpy.typing import NDArray

from objectgrabber.viewer.mesh_loader import load_triangles

#: RGBA colours [0-1] of the x, y and z axes of a drawn frame.
AXIS_COLOURS = ((0.9, 0.1, 0.1, 1.0), (0.1, 0.75, 0.1, 1.0), (0.1, 0.25, 0.95, 1.0))

#: msgpack extension codes of meshcat's typed arrays.
_UINT8_ARRAY = 0x12
_UINT32_ARRAY = 0x16
_FLOAT32_ARRAY = 0x17

SceneObject = dict[str, Any]


def _uuid() -> str:
    return str(uuid.uuid4())


def _typed_array(values: NDArray[Any], item_size: int) -> dict[str, Any]:
    """A three.js buffer attribute: float32 (positions), uint32 (indices) or uint8 (colours,
    normalised: 255 is 1.0) in meshcat's msgpack typed-array extension."""
    if values.dtype == np.float32:
        kind, code = "Float32Array", _FLOAT32_ARRAY
    elif values.dtype == np.uint8:
        kind, code = "Uint8Array", _UINT8_ARRAY
    else:
        kind, code = "Uint32Array", _UINT32_ARRAY
    return {
        "itemSize": item_size,
        "type": kind,
        "array": msgspec.msgpack.Ext(code, np.ascontiguousarray(values).tobytes()),
        "normalized": values.dtype == np.uint8,
    }


def hex_colour(rgba: Sequence[float]) -> int:
    """An RGB colour in [0, 1] as the 0xRRGGBB integer three.js wants."""
    r, g, b = (min(255, max(0, round(float(c) * 255))) for c in rgba[:3])
    return (r << 16) | (g << 8) | b


def material(rgba: Sequence[float]) -> dict[str, Any]:
    """A lit (Phong) material of colour ``rgba``, both faces drawn."""
    alpha = float(rgba[3]) if len(rgba) > 3 else 1.0
    return {
        "uuid": _uuid(),
        "type": "MeshPhongMaterial",
        "color": hex_colour(rgba),
        "reflectivity": 0.3,
        "side": 2,
        "transparent": alpha < 1.0,
        "opacity": alpha,
        "depthWrite": alpha >= 1.0,
    }


def _mesh(
    geometry: dict[str, Any], rgba: Sequence[float], matrix: NDArray[np.float64]
) -> SceneObject:
    mat = material(rgba)
    return {
        "metadata": {"version": 4.5, "type": "Object"},
        "geometries": [geometry],
        "materials": [mat],
        "object": {
            "uuid": _uuid(),
            "type": "Mesh",
            "geometry": geometry["uuid"],
            "material": mat["uuid"],
            "matrix": [float(v) for v in matrix.T.flatten()],
        },
    }


def box(size: Sequence[float], rgba: Sequence[float]) -> SceneObject:
    """A box of ``size`` [x, y, z] m centred on its frame."""
    x, y, z = (float(s) for s in size)
    geometry = {"uuid": _uuid(), "type": "BoxGeometry", "width": x, "height": y, "depth": z}
    return _mesh(geometry, rgba, np.eye(4))


def cylinder(radius: float, length: float, rgba: Sequence[float]) -> SceneObject:
    """A cylinder of ``radius`` and ``length`` [m] along z, centred on its frame."""
    geometry = {
        "uuid": _uuid(),
        "type": "CylinderGeometry",
        "radiusTop": float(radius),
        "radiusBottom": float(radius),
        "height": float(length),
        "radialSegments": 48,
    }
    turn = np.eye(4)  # three.js's y axis onto z: +90 deg about x
    turn[1:3, 1:3] = [[0.0, -1.0], [1.0, 0.0]]
    return _mesh(geometry, rgba, turn)


def sphere(radius: float, rgba: Sequence[float]) -> SceneObject:
    """A sphere of ``radius`` [m]."""
    geometry = {
        "uuid": _uuid(),
        "type": "SphereGeometry",
        "radius": float(radius),
        "widthSegments": 20,
        "heightSegments": 16,
    }
    return _mesh(geometry, rgba, np.eye(4))


def triangles(
    vertices: NDArray[np.float32], faces: NDArray[np.uint32], rgba: Sequence[float]
) -> SceneObject:
    """A triangle mesh: ``vertices`` N×3 [m] and ``faces`` M×3 vertex indices."""
    v = np.ascontiguousarray(vertices, dtype=np.float32)
    f = np.ascontiguousarray(faces, dtype=np.uint32)
    geometry = {
        "uuid": _uuid(),
        "type": "BufferGeometry",
        "data": {
            "attributes": {"position": _typed_array(v, 3)},
            "index": _typed_array(f, 1),
        },
    }
    return _mesh(geometry, rgba, np.eye(4))


def grid(
    centre: Sequence[float], size: float, spacing: float, rgba: Sequence[float]
) -> SceneObject:
    """A square grid of lines in the z = 0 plane: ``size`` [m] wide, lines ``spacing`` [m] apart."""
    cx, cy = float(centre[0]), float(centre[1])
    half = size / 2.0
    ticks = [float(t) for t in np.arange(-half, half + spacing / 2.0, spacing)]
    points: list[tuple[float, float, float]] = []
    for t in ticks:
        points += [(cx + t, cy - half, 0.0), (cx + t, cy + half, 0.0)]
        points += [(cx - half, cy + t, 0.0), (cx + half, cy + t, 0.0)]
    return line_segments(np.asarray(points, dtype=np.float32), rgba)


def _unlit(kind: str, geometry: dict[str, Any], mat: dict[str, Any]) -> SceneObject:
    """An object of three.js type ``kind`` (``LineSegments``, ``Points``) at its frame."""
    return {
        "metadata": {"version": 4.5, "type": "Object"},
        "geometries": [geometry],
        "materials": [mat],
        "object": {
            "uuid": _uuid(),
            "type": kind,
            "geometry": geometry["uuid"],
            "material": mat["uuid"],
            "matrix": [float(v) for v in np.eye(4).flatten()],
        },
    }


def line_segments(points: NDArray[np.float32], rgba: Sequence[float]) -> SceneObject:
    """Lines between ``points`` N×3 [m] taken two by two (N even)."""
    positions = np.ascontiguousarray(points, dtype=np.float32)
    geometry = {
        "uuid": _uuid(),
        "type": "BufferGeometry",
        "data": {"attributes": {"position": _typed_array(positions, 3)}},
    }
    mat = {"uuid": _uuid(), "type": "LineBasicMaterial", "color": hex_colour(rgba)}
    return _unlit("LineSegments", geometry, mat)


def points(positions: NDArray[np.float32], colours: NDArray[np.uint8], size: float) -> SceneObject:
    """A point cloud: ``positions`` N×3 [m], one RGB colour [0-255] each, drawn as squares
    ``size`` [m] wide (smaller with distance), as meshcat's ``PointCloud`` lowers it."""
    geometry = {
        "uuid": _uuid(),
        "type": "BufferGeometry",
        "data": {
            "attributes": {
                "position": _typed_array(np.ascontiguousarray(positions, dtype=np.float32), 3),
                "color": _typed_array(np.ascontiguousarray(colours, dtype=np.uint8), 3),
            }
        },
    }
    mat = {
        "uuid": _uuid(),
        "type": "PointsMaterial",
        "color": 0xFFFFFF,
        "size": float(size),
        "vertexColors": 2,
    }
    return _unlit("Points", geometry, mat)


def mesh_file(path: Path, rgba: Sequence[float]) -> SceneObject:
    """A mesh read from ``path`` (see :mod:`~objectgrabber.viewer.mesh_loader`) in one colour."""
    vertices, faces = load_triangles(path)
    return triangles(vertices, faces, rgba)


def axis_boxes(length: float) -> list[tuple[str, SceneObject, NDArray[np.float64]]]:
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

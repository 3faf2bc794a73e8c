"""Cheap per-link shapes of a robot, for a point-cloud self-filter (as MoveIt's robot_self_filter).

Each link's geometry is what the camera renders: its ``<visual>`` elements (and its
``<collision>`` elements when it has no visual), as convex pieces in the link's frame. URDF
boxes, cylinders and spheres are taken as they are. A mesh's surface is sampled (its vertices,
and points along its long edges) and bounded along its principal axes by 18-sided k-DOPs (a
box, six diagonal slabs cutting its edges, a sphere cutting its corners), cut into slabs where
that makes the pieces much tighter: an arm's tube is not bounded with its joints' bulges, nor a
pedestal's column with its wide foot. Meshes are read from the derived URDF's paths (slow
formats already converted to binary STL by :mod:`robots.mesh_cache`), once: the shapes are
cached as JSON in the cache folder, named by a digest of what they come from.
"""

from __future__ import annotations

import hashlib
import os
import xml.etree.ElementTree as ET
from importlib import metadata
from pathlib import Path
from typing import Literal

import msgspec
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from robots.cache import cache_folder
from robots.mesh_cache import read_triangles
from robots.spec import RobotSpec, RobotSpecError
from robots.urdf import derived_urdf_text, source_urdf

#: Bumped when the derivation changes, so old cache entries are not reused.
FORMAT_VERSION = 10
#: The diagonal directions of a mesh piece's k-DOP, in its box's axes (unit vectors).
DIAGONALS = np.array(
    [[1, 1, 0], [1, -1, 0], [1, 0, 1], [1, 0, -1], [0, 1, 1], [0, 1, -1]], dtype=float
) / np.sqrt(2.0)
#: Most levels of cutting a mesh's box into slabs.
MAX_DEPTH = 2
#: A box is cut when its slabs' boxes take at most this fraction of its volume.
SPLIT_GAIN = 0.7
#: Boxes are not cut along a side shorter than twice this [m]: it would only multiply them.
MIN_SIDE = 0.04
#: Surface sampling along a long triangle [m], and most samples along one of its edges.
SPACING = 0.01
MAX_STEPS = 200

Array = NDArray[np.float64]


class LinkShape(msgspec.Struct, frozen=True):
    """One convex piece of a link in the link's frame: centre [m], rotation (row-major 3 × 3,
    the shape's axes as columns) and size: a box's half extents [m], a cylinder's (radius,
    radius, half length) about its z axis, a sphere's (radius, radius, radius); a point is in
    it when it is in that shape, within ``radius`` of the centre and within ``diagonal``."""

    link: str
    kind: Literal["box", "cylinder", "sphere"]
    centre: tuple[float, float, float]
    rotation: tuple[float, ...]
    half: tuple[float, float, float]
    #: the farthest its geometry reaches from the centre [m]
    radius: float
    #: a mesh's half extents [m] along :data:`DIAGONALS` from the centre (in the shape's axes),
    #: which cut the box's edges and corners off (an 18-sided k-DOP: a round link's box reaches
    #: ~0.4 r beyond it at its edges); none for a primitive
    diagonal: tuple[float, ...] = ()


def _floats(text: str | None, default: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split()) if text else default


def _shape(
    link: str,
    kind: str,
    centre: Array,
    rotation: Array,
    half: Array,
    radius: float | None = None,
    diagonal: tuple[float, ...] = (),
) -> LinkShape:
    if radius is None:  # a primitive's own reach
        radius = float(
            np.linalg.norm(half)
            if kind == "box"
            else np.hypot(half[0], half[2])
            if kind == "cylinder"
            else half[0]
        )
    return LinkShape(
        link,
        kind,  # type: ignore[arg-type]
        (float(centre[0]), float(centre[1]), float(centre[2])),
        tuple(float(v) for v in rotation.ravel()),
        (float(half[0]), float(half[1]), float(half[2])),
        radius,
        diagonal,
    )


def surface_points(vertices: Array, triangles: NDArray[np.int64], spacing: float) -> Array:
    """Points [m] on a mesh's triangles' edges no farther than ``spacing`` apart: the corners
    and, along a long edge, points between them (a tube's triangles run its whole length).

    Edges are enough for what the points bound: the part of a triangle inside a slab (a box's
    cut) is a polygon whose corners all lie on the triangle's edges, so its extent along any
    direction is its edges' extent there, to within ``spacing``."""
    corners = vertices[triangles]  # (m, 3, 3)
    ends = np.roll(corners, -1, axis=1)  # each corner's edge runs to the next corner
    lengths = np.linalg.norm(ends - corners, axis=2)  # (m, 3)
    steps = np.clip(np.ceil(lengths / spacing), 1, MAX_STEPS).astype(int)
    points = [vertices[np.unique(triangles)]]
    starts, stops = corners.reshape(-1, 3), ends.reshape(-1, 3)
    flat = steps.reshape(-1)
    for k in np.unique(flat[flat > 1]):
        pick = flat == k
        fractions = np.arange(1, k)[:, None, None] / k  # (k - 1, 1, 1)
        a, b = starts[pick], stops[pick]
        points.append((a + fractions * (b - a)).reshape(-1, 3))
    return np.concatenate(points)


def _volume(points: Array) -> float:
    return float(np.prod(points.max(axis=0) - points.min(axis=0))) if len(points) else 0.0


def _split(points: Array, depth: int) -> list[Array]:
    """The point sets to box: ``points`` cut into 2, 3 or 4 equal slabs along one of its box's
    axes, whichever makes the slabs' boxes smallest, while they take at most
    :data:`SPLIT_GAIN` of its box's volume (a pedestal's column and its wide foot, an arm's
    tube and the joints at its ends); :data:`MAX_DEPTH` levels at most."""
    low, high = points.min(axis=0), points.max(axis=0)
    if depth >= MAX_DEPTH:
        return [points]
    best: list[Array] = [points]
    best_volume = SPLIT_GAIN * float(np.prod(high - low))
    for axis in range(3):
        if high[axis] - low[axis] < 2 * MIN_SIDE:
            continue
        for count in (2, 3, 4):
            edges = np.linspace(low[axis], high[axis], count + 1)[1:-1]
            slab = np.searchsorted(edges, points[:, axis])
            parts = [points[slab == k] for k in range(count)]
            volume = sum(_volume(part) for part in parts)
            if volume < best_volume:
                best, best_volume = [part for part in parts if len(part)], volume
    if len(best) == 1:
        return best
    return [piece for part in best for piece in _split(part, depth + 1)]


def mesh_boxes(link: str, vertices: Array, triangles: NDArray[np.int64]) -> list[LinkShape]:
    """Oriented boxes [m] enclosing a mesh's surface (vertices in the link's frame) along its
    principal axes, split where that makes them much tighter (:func:`_split`). The surface
    between samples lies within their hull, but where a cut crosses a triangle, within the
    self-filter's margin of the boxes (the samples are 1 cm apart, the margin 2 cm)."""
    points = surface_points(vertices, triangles, SPACING)
    centre = points.mean(axis=0)
    _, axes = np.linalg.eigh(np.cov((points - centre).T))
    shapes = []
    for part in _split((points - centre) @ axes, 0):
        low, high = part.min(axis=0), part.max(axis=0)
        middle = (low + high) / 2
        radius = float(np.linalg.norm(part - middle, axis=1).max())
        diagonal = tuple(float(v) for v in np.abs((part - middle) @ DIAGONALS.T).max(axis=0))
        shapes.append(
            _shape(link, "box", centre + axes @ middle, axes, (high - low) / 2, radius, diagonal)
        )
    return shapes


def _read_mesh(filename: str, scale: tuple[float, ...]) -> tuple[Array, NDArray[np.int64]]:
    path = Path(filename)
    if not path.is_file():
        raise RobotSpecError(f"mesh file {path} not found")
    vertices, triangles = read_triangles(path)
    return vertices * np.asarray(scale, dtype=float), triangles


def element_shapes(link: str, element: ET.Element) -> list[LinkShape]:
    """The shapes of one ``<visual>`` or ``<collision>`` element, in the link's frame."""
    origin = element.find("origin")
    xyz = np.array(_floats(origin.get("xyz") if origin is not None else None, (0.0, 0.0, 0.0)))
    rpy = _floats(origin.get("rpy") if origin is not None else None, (0.0, 0.0, 0.0))
    rotation = np.asarray(pin.rpy.rpyToMatrix(*rpy), dtype=float)
    geometry = element.find("geometry")
    if geometry is None or len(geometry) == 0:
        return []
    geo = geometry[0]
    if geo.tag == "box":
        size = np.array(_floats(geo.get("size"), (0.0, 0.0, 0.0)))
        return [_shape(link, "box", xyz, rotation, size / 2)]
    if geo.tag == "cylinder":
        r, half = float(geo.get("radius", 0)), float(geo.get("length", 0)) / 2
        return [_shape(link, "cylinder", xyz, rotation, np.array([r, r, half]))]
    if geo.tag == "sphere":
        r = float(geo.get("radius", 0))
        return [_shape(link, "sphere", xyz, rotation, np.array([r, r, r]))]
    if geo.tag == "mesh":
        vertices, triangles = _read_mesh(
            geo.get("filename", ""), _floats(geo.get("scale"), (1.0, 1.0, 1.0))
        )
        boxes = mesh_boxes(link, vertices, triangles)
        return [
            _shape(
                link,
                "box",
                xyz + rotation @ np.array(b.centre),
                rotation @ np.array(b.rotation).reshape(3, 3),
                np.array(b.half),
                b.radius,
                b.diagonal,
            )
            for b in boxes
        ]
    return []


def derive_shapes(urdf_text: str) -> list[LinkShape]:
    """Every link's shapes: its visual elements, or its collision elements when it has none."""
    shapes: list[LinkShape] = []
    for link in ET.fromstring(urdf_text).iter("link"):
        name = link.get("name", "")
        elements = link.findall("visual") or link.findall("collision")
        for element in elements:
            shapes.extend(element_shapes(name, element))
    return shapes


def shapes_key(spec: RobotSpec) -> str:
    """What the shapes are derived from, hashed (SHA-256, hex): the packaged URDF's bytes, the
    robot's data (its extra links and collision overrides) and the installed model package's
    version (its meshes change only with it); cheap, where hashing the meshes themselves would
    cost a Baxter start ~40 ms."""
    digest = hashlib.sha256(source_urdf(spec).read_bytes())
    digest.update(msgspec.json.encode(spec))
    digest.update(metadata.version("example-robot-data").encode())
    return digest.hexdigest()


def link_shapes(spec: RobotSpec) -> list[LinkShape]:
    """The robot's link shapes, derived once (:func:`derive_shapes`) and cached (JSON) by
    :func:`shapes_key`."""
    cached = (
        cache_folder("link_shapes") / f"{spec.name}-{shapes_key(spec)[:20]}-v{FORMAT_VERSION}.json"
    )
    if cached.is_file():
        try:
            return msgspec.json.decode(cached.read_bytes(), type=list[LinkShape])
        except msgspec.DecodeError:
            pass  # a damaged entry is derived again and replaced below
    shapes = derive_shapes(derived_urdf_text(spec))
    tmp = cached.with_name(f"{cached.name}.{os.getpid()}.tmp")
    tmp.write_bytes(msgspec.json.encode(shapes))
    tmp.replace(cached)  # atomic: a concurrent process sees the whole file or none
    return shapes

"""Cheap per-link shapes of a robot, for a point-cloud self-filter (as MoveIt's robot_self_filter).

Each link's geometry is what the camera renders: its ``<visual>`` elements (and its
``<collision>`` elements when it has no visual), as oriented boxes, cylinders and spheres in the
link's frame. URDF primitives are taken as they are; a mesh becomes oriented boxes along its
principal axes (PCA of its vertices), an elongated mesh split into slabs along its longest axis
so that an arm's tube is not boxed with its joints' bulges. Meshes are read from the derived
URDF's paths (slow formats already converted to binary STL by :mod:`robots.mesh_cache`), once:
the shapes are cached as JSON in the cache folder, named by a digest of what they come from.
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
FORMAT_VERSION = 1
#: Most slabs a mesh is split into along its longest axis.
MAX_SLABS = 6
#: Shortest slab [m]: thinner ones would only multiply the shapes.
MIN_SLAB = 0.05

Array = NDArray[np.float64]


class LinkShape(msgspec.Struct, frozen=True):
    """One convex piece of a link in the link's frame: centre [m], rotation (row-major 3 × 3,
    the shape's axes as columns) and size: a box's half extents [m], a cylinder's (radius,
    radius, half length) about its z axis, a sphere's (radius, radius, radius)."""

    link: str
    kind: Literal["box", "cylinder", "sphere"]
    centre: tuple[float, float, float]
    rotation: tuple[float, ...]
    half: tuple[float, float, float]


def _floats(text: str | None, default: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split()) if text else default


def _shape(link: str, kind: str, centre: Array, rotation: Array, half: Array) -> LinkShape:
    return LinkShape(
        link,
        kind,  # type: ignore[arg-type]
        (float(centre[0]), float(centre[1]), float(centre[2])),
        tuple(float(v) for v in rotation.ravel()),
        (float(half[0]), float(half[1]), float(half[2])),
    )


def mesh_boxes(link: str, vertices: Array, triangles: NDArray[np.int64]) -> list[LinkShape]:
    """Oriented boxes [m] enclosing a mesh (vertices in the link's frame): its principal axes,
    split into slabs along the longest when it is elongated; each slab's box encloses every
    triangle reaching into it (conservative for long triangles)."""
    used = vertices[np.unique(triangles)]
    centre = used.mean(axis=0)
    _, axes = np.linalg.eigh(np.cov((used - centre).T))
    local = (vertices - centre) @ axes  # the principal axes' coordinates
    low, high = local[np.unique(triangles)].min(axis=0), local[np.unique(triangles)].max(axis=0)
    extent = high - low
    longest = int(np.argmax(extent))
    cross = [k for k in range(3) if k != longest]
    width = max(float(extent[cross].max()), MIN_SLAB)
    slabs = int(np.clip(round(float(extent[longest]) / width), 1, MAX_SLABS))
    corners = local[triangles]  # (m, 3 corners, 3)
    along = corners[:, :, longest]
    t_low, t_high = along.min(axis=1), along.max(axis=1)
    edges = np.linspace(low[longest], high[longest], slabs + 1)
    shapes = []
    for k in range(slabs):
        touching = (t_high >= edges[k]) & (t_low <= edges[k + 1])
        if not np.any(touching):
            continue
        part = corners[touching].reshape(-1, 3)
        lo, hi = part.min(axis=0), part.max(axis=0)
        lo[longest], hi[longest] = max(lo[longest], edges[k]), min(hi[longest], edges[k + 1])
        mid = (lo + hi) / 2
        shapes.append(_shape(link, "box", centre + axes @ mid, axes, (hi - lo) / 2))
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

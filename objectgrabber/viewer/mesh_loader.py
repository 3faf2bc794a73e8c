"""Mesh files (COLLADA, STL, OBJ, ...) read into triangle arrays with coal (pinocchio's loader,
through :func:`robots.mesh_cache.read_triangles`).

The browser then gets compact binary arrays (float32 vertices, uint32 triangle indices) instead
of the file's text: the UR10's 9 MB of COLLADA become 2 MB that WebGL takes as they are, where
parsing the COLLADA text in a software-rendered page took many seconds. Reading a mesh file
takes ~0.1 s, so the arrays are cached (``.npz``, keyed by path, size and modification time) in
the objectgrabber cache folder (``$GRABBER_CACHE_DIR``, default ``<tmp>/objectgrabber-<uid>``,
the folder of the derived URDFs).
"""

from __future__ import annotations

import hashlib
import logging
import os
from functools import cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from objectgrabber.viewer.errors import ViewerModelError
from robots.cache import cache_folder
from robots.mesh_cache import read_triangles
from robots.spec import RobotSpecError

log = logging.getLogger(__name__)

Triangles = tuple[NDArray[np.float32], NDArray[np.uint32]]


def cache_dir() -> Path:
    """The folder of cached mesh arrays (created on first use)."""
    return cache_folder("viewer-meshes")


def _read(path: Path) -> Triangles:
    try:
        vertices, triangles = read_triangles(path)
    except RobotSpecError as exc:
        raise ViewerModelError(str(exc)) from exc
    if len(vertices) == 0:
        raise ViewerModelError(f"mesh file {path} holds no triangles")
    return vertices.astype(np.float32), triangles.astype(np.uint32)


@cache
def load_triangles(path: Path) -> Triangles:
    """The vertices (N×3, metres, in the mesh file's frame) and triangles (M×3) of a mesh file."""
    try:
        stat = path.stat()
    except OSError as exc:
        raise ViewerModelError(f"mesh file {path}: {exc.strerror or exc}") from exc
    key = hashlib.sha256(f"{path.resolve()}|{stat.st_size}|{stat.st_mtime_ns}".encode())
    cached = cache_dir() / f"{path.stem}-{key.hexdigest()[:16]}.npz"
    if cached.is_file():
        with np.load(cached) as data:
            return data["vertices"].astype(np.float32), data["triangles"].astype(np.uint32)
    vertices, triangles = _read(path)
    tmp = cached.with_suffix(f".{os.getpid()}.tmp.npz")
    np.savez(tmp, vertices=vertices, triangles=triangles)
    tmp.replace(cached)
    log.debug("viewer: cached %s (%d triangles)", path.name, len(triangles))
    return vertices, triangles

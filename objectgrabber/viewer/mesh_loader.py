"""Mesh files (COLLADA, STL, OBJ, ...) read into triangle arrays with coal (pinocchio's loader).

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
import tempfile
from functools import cache
from pathlib import Path

import coal
import numpy as np
from numpy.typing import NDArray

from objectgrabber.viewer.errors import ViewerModelError

log = logging.getLogger(__name__)

Triangles = tuple[NDArray[np.float32], NDArray[np.uint32]]


def cache_dir() -> Path:
    """The folder of cached mesh arrays (created on first use)."""
    root = os.environ.get("GRABBER_CACHE_DIR")
    base = Path(root) if root else Path(tempfile.gettempdir()) / f"objectgrabber-{os.getuid()}"
    folder = base / "viewer-meshes"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def _read(path: Path) -> Triangles:
    try:
        model = coal.MeshLoader().load(str(path), np.ones(3))
    except (RuntimeError, ValueError) as exc:
        raise ViewerModelError(f"mesh file {path}: {exc}") from exc
    vertices = np.asarray(model.vertices(), dtype=np.float32).reshape(-1, 3)
    triangles = np.empty((model.num_tris, 3), dtype=np.uint32)
    for index in range(model.num_tris):
        tri = model.tri_indices(index)
        triangles[index] = (tri[0], tri[1], tri[2])
    if len(vertices) == 0 or len(triangles) == 0:
        raise ViewerModelError(f"mesh file {path} holds no triangles")
    return vertices, triangles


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

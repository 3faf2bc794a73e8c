"""Meshes converted once into a form that loads fast, cached by the mesh file's content.

PyBullet parses a COLLADA (``.dae``) file's XML on every load: the robots' visual meshes (UR10
7 files, 4.6 MB; Baxter 30 files, 20 MB) took 0.5 s and 1.6–1.9 s of CPU at each executor start,
where the same geometry as binary STL loads in a few milliseconds. :func:`fast_mesh` converts a
slow mesh file once — its triangles read with coal (assimp underneath, the loader pinocchio and
the viewer use), written as binary STL — into the cache folder (``$GRABBER_CACHE_DIR``, default
``<tmp>/objectgrabber-<uid>``, beside the derived URDFs), named by the SHA-256 of the source
file's bytes: a changed mesh gets a new entry, an unchanged one is never parsed again, and every
process of the machine shares the files.

Only geometry is kept. That is all PyBullet takes from a COLLADA file here: a visual's colour
comes from the URDF's ``<material>`` (PyBullet reports the same ``rgbaColor`` either way), so
renders are unchanged (tests/test_mesh_cache.py compares link bounding boxes and a depth image).
Collision meshes are left as they are: PyBullet builds a convex hull of a moving link's mesh
and reads the robots' collision files in 10–40 ms.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np

from robots.cache import cache_folder
from robots.spec import RobotSpecError

#: Mesh formats PyBullet parses slowly, by lower-case suffix.
SLOW_FORMATS = frozenset({".dae"})
#: Bumped when the conversion changes, so old entries are not reused.
FORMAT_VERSION = 1
#: Bytes read at a time while hashing.
_CHUNK = 1 << 20


def content_digest(path: Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    digest = hashlib.sha256()
    with path.open("rb") as stream:
        while chunk := stream.read(_CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


#: A binary STL facet: normal, three corners, attribute byte count.
_FACET = np.dtype([("normal", "<f4", 3), ("corners", "<f4", (3, 3)), ("attribute", "<u2")])


def read_binary_stl(path: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """A binary STL file's vertices (N×3, shared corners merged) and triangles (M×3 indices),
    read with numpy; None when the file is not binary STL (ASCII STL, another format)."""
    if path.suffix.lower() != ".stl":
        return None
    data = path.read_bytes()
    if len(data) < 84:
        return None
    count = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
    if len(data) != 84 + count * _FACET.itemsize:
        return None  # ASCII STL (or a damaged file: the general loader says what is wrong)
    corners = np.ascontiguousarray(
        np.frombuffer(data, dtype=_FACET, offset=84)["corners"].reshape(-1, 3)
    )
    # Merge equal corners by their 12 bytes (a 1-D sort, 3x faster than unique rows).
    unique, index = np.unique(corners.view(np.dtype((np.void, 12))).ravel(), return_inverse=True)
    vertices = unique.view("<f4").reshape(-1, 3).astype(np.float64)
    return vertices, index.reshape(-1, 3).astype(np.int64)


def read_triangles(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A mesh file's vertices (N×3 [file units]) and triangles (M×3 vertex indices)."""
    try:
        fast = read_binary_stl(path)
    except OSError as exc:
        raise RobotSpecError(f"mesh file {path}: {exc.strerror or exc}") from exc
    if fast is not None:
        if len(fast[1]) == 0:
            raise RobotSpecError(f"mesh file {path} holds no triangles")
        return fast
    import coal  # only for other formats: importing coal costs ~0.2 s

    try:
        model = coal.MeshLoader().load(str(path), np.ones(3))
    except (RuntimeError, ValueError) as exc:
        raise RobotSpecError(f"mesh file {path}: {exc}") from exc
    vertices = np.asarray(model.vertices(), dtype=np.float64).reshape(-1, 3)
    triangles = np.empty((model.num_tris, 3), dtype=np.int64)
    for index in range(model.num_tris):
        corner = model.tri_indices(index)
        triangles[index] = (corner[0], corner[1], corner[2])
    if len(triangles) == 0:
        raise RobotSpecError(f"mesh file {path} holds no triangles")
    return vertices, triangles


def write_binary_stl(path: Path, vertices: np.ndarray, triangles: np.ndarray) -> None:
    """Write triangles as binary STL (80-byte header, count, per facet normal + 3 corners)."""
    corners = vertices[triangles].astype(np.float32)  # M×3×3
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    lengths = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, lengths, out=np.zeros_like(normals), where=lengths > 0)
    records = np.zeros(len(triangles), dtype=_FACET)
    records["normal"] = normals
    records["corners"] = corners
    header = b"objectgrabber mesh cache".ljust(80, b" ")
    with path.open("wb") as stream:
        stream.write(header)
        stream.write(np.uint32(len(triangles)).tobytes())
        stream.write(records.tobytes())


def fast_mesh(path: Path) -> Path:
    """``path`` itself for a format PyBullet reads fast, else its cached binary-STL copy
    (converted now if the cache has none for these bytes)."""
    if path.suffix.lower() not in SLOW_FORMATS:
        return path
    try:
        digest = content_digest(path)
    except OSError as exc:
        raise RobotSpecError(f"mesh file {path}: {exc.strerror or exc}") from exc
    cached = cache_folder("meshes") / f"{path.stem}-{digest[:20]}-v{FORMAT_VERSION}.stl"
    if not cached.is_file():
        vertices, triangles = read_triangles(path)
        tmp = cached.with_name(f"{cached.name}.{os.getpid()}.tmp")
        write_binary_stl(tmp, vertices, triangles)
        tmp.replace(cached)  # atomic: a concurrent process sees the whole file or none
    return cached

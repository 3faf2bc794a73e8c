"""The mesh cache: COLLADA visuals converted once to binary STL, keyed by the file's bytes."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pybullet
import pytest

from robots import mesh_cache, urdf
from robots.spec import RobotSpecError, load_robot

UR10_SHOULDER = "robots/ur_description/meshes/ur10/visual/shoulder.dae"


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("GRABBER_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache" / "meshes"


def test_a_collada_file_is_converted_once_and_keyed_by_its_bytes(
    cache: Path, tmp_path: Path
) -> None:
    source = urdf.example_robot_data_share() / UR10_SHOULDER
    first = mesh_cache.fast_mesh(source)
    assert first.parent == cache and first.suffix == ".stl"
    count = int(np.frombuffer(first.read_bytes()[80:84], dtype="<u4")[0])
    assert first.stat().st_size == 84 + 50 * count and count > 1000
    vertices, _ = mesh_cache.read_triangles(source)
    stl_corners = np.frombuffer(
        first.read_bytes()[84:],
        dtype=np.dtype([("n", "<f4", 3), ("c", "<f4", (3, 3)), ("a", "<u2")]),
    )["c"].reshape(-1, 3)
    np.testing.assert_allclose(stl_corners.min(0), vertices.min(0), atol=1e-6)
    np.testing.assert_allclose(stl_corners.max(0), vertices.max(0), atol=1e-6)
    made = first.stat().st_mtime_ns
    copy = tmp_path / "elsewhere" / "shoulder.dae"
    copy.parent.mkdir()
    copy.write_bytes(source.read_bytes())
    assert mesh_cache.fast_mesh(copy) == first  # same bytes, same entry: not parsed again
    assert first.stat().st_mtime_ns == made
    copy.write_bytes(source.read_bytes().replace(b"</COLLADA>", b"</COLLADA>\n"))
    assert mesh_cache.fast_mesh(copy) != first  # other bytes, other entry


def test_fast_formats_pass_through_and_a_broken_file_says_which(
    cache: Path, tmp_path: Path
) -> None:
    stl = urdf.example_robot_data_share() / "robots/ur_description/meshes/ur10/collision/base.stl"
    assert mesh_cache.fast_mesh(stl) == stl
    broken = tmp_path / "broken.dae"
    broken.write_text("<COLLADA>not a mesh")
    with pytest.raises(RobotSpecError, match=r"broken\.dae"):
        mesh_cache.fast_mesh(broken)
    with pytest.raises(RobotSpecError, match=r"missing\.dae"):
        mesh_cache.fast_mesh(tmp_path / "missing.dae")


def _depth(urdf_text: str, folder: Path) -> np.ndarray:
    path = folder / f"robot-{abs(hash(urdf_text))}.urdf"
    path.write_text(urdf_text)
    client = pybullet.connect(pybullet.DIRECT)
    try:
        pybullet.loadURDF(str(path), useFixedBase=True, physicsClientId=client)
        view = pybullet.computeViewMatrix([1.8, 1.2, 1.6], [0, 0, 0.8], [0, 0, 1])
        projection = pybullet.computeProjectionMatrixFOV(60, 1.0, 0.1, 5.0)
        image = pybullet.getCameraImage(
            120, 120, view, projection, renderer=pybullet.ER_TINY_RENDERER,
            physicsClientId=client,
        )  # fmt: skip
        return np.asarray(image[3], dtype=float).reshape(120, 120)
    finally:
        pybullet.disconnect(client)


def test_the_ur10_renders_the_same_from_the_cached_meshes(
    cache: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    spec = load_robot("ur10")
    cached = urdf.derived_urdf_text(spec)
    assert re.findall(r'filename="[^"]+\.dae"', cached) == []
    monkeypatch.setattr(urdf, "fast_mesh", lambda path: path)  # the packaged COLLADA files
    original = urdf.derived_urdf_text(spec)
    assert len(re.findall(r'filename="[^"]+\.dae"', original)) == 7
    np.testing.assert_array_equal(_depth(cached, tmp_path), _depth(original, tmp_path))

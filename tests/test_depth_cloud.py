"""The shared pinhole deprojection (objectgrabber.depth_cloud) and the viewer's cloud from it:
synthetic depth images of known geometry, no simulator."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from objectgrabber import depth_cloud
from objectgrabber import transforms as tf
from objectgrabber.viewer import shapes
from objectgrabber.viewer.cloud import MAX_POINTS, to_cloud
from schemas.camera import CameraInfo, DepthImage, ImageHeader
from schemas.geometry import Header, PoseStamped

#: The world file's camera (robots/worlds/cafe_table.toml), with an off-centre principal point
#: and fx ≠ fy so that a swapped or misplaced intrinsic shows.
EYE, TARGET = (1.45, -0.2, 1.55), (0.6, -0.2, 0.775)
WIDTH, HEIGHT, FX, FY, CX, CY = 640, 480, 525.0, 531.0, 318.2, 242.7
SCALE = 0.001  # [m] a depth unit: 1 mm quantisation
TABLE_Z = 0.775  # [m]
POSE = tf.look_at(EYE, TARGET)


def camera(pose: np.ndarray = POSE) -> CameraInfo:
    return CameraInfo(
        WIDTH, HEIGHT, FX, FY, CX, CY, SCALE, 0.5, 4.0, PoseStamped(tf.to_pose(pose), Header())
    )


def rays(pose: np.ndarray) -> np.ndarray:
    """Each pixel's ray in world per unit of optical depth, row-major, shape (h·w, 3)."""
    u, v = np.meshgrid(np.arange(WIDTH, dtype=float), np.arange(HEIGHT, dtype=float))
    optical = np.column_stack([((u - CX) / FX).ravel(), ((v - CY) / FY).ravel()])
    return np.column_stack([optical, np.ones(len(optical))]) @ pose[:3, :3].T


def plane_image(pose: np.ndarray, z: float) -> tuple[DepthImage, np.ndarray]:
    """The depth image of the horizontal plane at height ``z`` [m] seen from ``pose``,
    quantised to :data:`SCALE` (0 where the ray misses it), and the exact depth [m]."""
    directions = rays(pose)
    with np.errstate(divide="ignore"):
        depth = (z - pose[2, 3]) / directions[:, 2]
    depth[~np.isfinite(depth) | (depth <= 0) | (depth > 4.0)] = 0.0
    units = np.round(depth / SCALE).astype("<u2")
    image = DepthImage(ImageHeader("camera_optical_frame", 1.0), WIDTH, HEIGHT, units.tobytes())
    return image, depth


def test_a_plane_at_a_known_distance_deprojects_onto_that_plane_within_the_quantum() -> None:
    pose = POSE
    image, exact = plane_image(pose, TABLE_Z)
    points = depth_cloud.point_cloud(image, camera(pose))
    seen = np.flatnonzero(np.round(exact / SCALE))
    assert len(points) == len(seen) == WIDTH * HEIGHT  # the plane fills the view
    directions = rays(pose)[seen]
    # half a depth unit along the optical axis moves a point by half a unit along its ray
    bound = 0.5 * SCALE * np.abs(directions[:, 2]) + 1e-9
    assert np.all(np.abs(points[:, 2] - TABLE_Z) <= bound)
    where = pose[:3, 3] + directions * exact[seen, None]  # the ray meets the plane
    reach = 0.5 * SCALE * np.linalg.norm(directions, axis=1) + 1e-9
    assert np.all(np.linalg.norm(points - where, axis=1) <= reach)
    # the optical axis (the principal point) hits the target
    centre = round(CY) * WIDTH + round(CX)
    assert np.linalg.norm(points[centre, :2] - TARGET[:2]) < 0.005


def test_a_camera_looking_level_returns_only_the_rows_below_the_horizon() -> None:
    level = tf.look_at(EYE, (0.0, -0.2, EYE[2]))  # optical axis horizontal
    image, _ = plane_image(level, TABLE_Z)
    depth = depth_cloud.depth_array(image, camera(level))
    rows = np.flatnonzero(depth.any(axis=1))
    assert rows.min() > CY  # image y points down: the plane is below the horizon only
    points = depth_cloud.point_cloud(image, camera(level))
    assert len(points) == np.count_nonzero(depth)
    assert np.all(np.abs(points[:, 2] - TABLE_Z) <= 0.5 * SCALE * 1.5)


def test_bad_images_and_a_blind_camera_are_refused_with_the_reason() -> None:
    info = camera()
    small = DepthImage(ImageHeader("camera_optical_frame", 0.0), WIDTH, HEIGHT, b"\x00" * 10)
    with pytest.raises(depth_cloud.DepthImageError, match="expected 614400"):
        depth_cloud.point_cloud(small, info)
    other = msgspec.structs.replace(small, encoding="32FC1")
    with pytest.raises(depth_cloud.DepthImageError, match="32FC1"):
        depth_cloud.point_cloud(other, info)
    empty = DepthImage(ImageHeader("x", 0.0), WIDTH, HEIGHT, bytes(2 * WIDTH * HEIGHT))
    assert depth_cloud.point_cloud(empty, info).shape == (0, 3)
    with pytest.raises(depth_cloud.NoReturnsError, match="returns in 0 of 307200 pixels"):
        depth_cloud.point_cloud(empty, info, min_returns=0.01)


def test_the_viewers_cloud_is_subsampled_coloured_by_height_and_encoded_for_meshcat() -> None:
    pose = POSE
    image, _ = plane_image(pose, TABLE_Z)
    # a 10 cm step up in the middle rows: those pixels see a plane 0.1 m higher
    raised, _ = plane_image(pose, TABLE_Z + 0.1)
    units = np.frombuffer(image.depth, "<u2").reshape(HEIGHT, WIDTH).copy()
    units[200:280] = np.frombuffer(raised.depth, "<u2").reshape(HEIGHT, WIDTH)[200:280]
    image = msgspec.structs.replace(image, depth=units.tobytes())
    shift = tf.make([0.0, 0.0, 0.5])  # system_ref_frame 0.5 m above world
    cloud = to_cloud(image, camera(pose), shift)
    assert cloud.returns == WIDTH * HEIGHT and cloud.step == 6
    assert len(cloud.points) <= MAX_POINTS and cloud.points.dtype == np.float32
    z = cloud.points[:, 2]
    low, high = z < TABLE_Z + 0.55, z > TABLE_Z + 0.55
    assert np.allclose(z[low], TABLE_Z + 0.5, atol=0.002)
    assert np.allclose(z[high], TABLE_Z + 0.6, atol=0.002)
    assert cloud.heights == pytest.approx((TABLE_Z + 0.5, TABLE_Z + 0.6), abs=0.002)
    # low is blue, high is red
    assert np.all(cloud.colours[low][:, 2] > cloud.colours[low][:, 0])
    assert np.all(cloud.colours[high][:, 0] > cloud.colours[high][:, 2])
    obj = shapes.points(cloud.points, cloud.colours, 0.005)
    encoded = msgspec.msgpack.decode(msgspec.msgpack.encode(obj))
    attributes = encoded["geometries"][0]["data"]["attributes"]
    assert attributes["color"]["normalized"] and attributes["color"]["type"] == "Uint8Array"
    position = np.frombuffer(attributes["position"]["array"].data, np.float32).reshape(-1, 3)
    assert np.array_equal(position, cloud.points)
    assert encoded["object"]["type"] == "Points"
    assert encoded["materials"][0]["type"] == "PointsMaterial"

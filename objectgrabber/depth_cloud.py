"""Depth image → point cloud: the pinhole deprojection of ``camera/info`` (docs/perception.md).

Pure maths on the wire types, shared by object_finder and the viewer. A pixel (u, v) of depth
d (along the optical axis, units of ``depth_scale``) is the point
``pose · (d·s·(u − cx)/fx, d·s·(v − cy)/fy, d·s)`` in the frame of ``camera/info``'s pose
(``system_ref_frame``); 0 is no return.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from objectgrabber import transforms as tf
from schemas.camera import DEPTH_ENCODING, CameraInfo, DepthImage

Points = NDArray[np.float64]


class DepthCloudError(Exception):
    """Root of every error raised by :mod:`objectgrabber.depth_cloud`."""


class DepthImageError(DepthCloudError):
    """A depth image whose size or encoding does not match the camera's info."""


class NoReturnsError(DepthCloudError):
    """Too few pixels of the image return: the camera sees nothing within its range."""


@lru_cache(maxsize=4)
def _rays(
    width: int, height: int, fx: float, fy: float, cx: float, cy: float
) -> NDArray[np.float64]:
    """Per pixel, the ray's (x, y) in the optical frame per unit of depth, shape (h·w, 2)."""
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    return np.column_stack([((u - cx) / fx).ravel(), ((v - cy) / fy).ravel()])


@lru_cache(maxsize=4)
def _directions(
    width: int,
    height: int,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    rotation: tuple[float, ...],
) -> NDArray[np.float64]:
    """Per pixel, the ray in the pose's frame per unit of depth, shape (h·w, 3), for the
    camera's ``rotation`` (row-major 3 × 3): a point is its depth times this plus the camera's
    position, one pass over the returns instead of a matrix product."""
    rays = _rays(width, height, fx, fy, cx, cy)
    optical = np.column_stack([rays, np.ones(len(rays))])
    return np.ascontiguousarray(optical @ np.array(rotation).reshape(3, 3).T)


def depth_array(image: DepthImage, info: CameraInfo) -> NDArray[np.uint16]:
    """The image's depths [units of ``depth_scale``] as a (height, width) array; raises
    :class:`DepthImageError` when the image does not match ``info``."""
    if image.encoding != DEPTH_ENCODING:
        raise DepthImageError(f"depth encoding {image.encoding!r}; expected {DEPTH_ENCODING!r}")
    if (image.width, image.height) != (info.width, info.height):
        raise DepthImageError(
            f"depth image is {image.width} × {image.height} px; camera/info says "
            f"{info.width} × {info.height}"
        )
    expected = 2 * info.width * info.height
    if len(image.depth) != expected:
        raise DepthImageError(f"depth image has {len(image.depth)} bytes; expected {expected}")
    return np.frombuffer(image.depth, dtype="<u2").reshape(info.height, info.width)


def camera_key(info: CameraInfo) -> tuple[float, ...]:
    """What identifies the camera's view: its pose [m, quaternion] and intrinsics [px]."""
    pose = info.pose.pose
    p, q = pose.position, pose.orientation
    return (
        p.x,
        p.y,
        p.z,
        q.x,
        q.y,
        q.z,
        q.w,
        info.width,
        info.height,
        info.fx,
        info.fy,
        info.cx,
        info.cy,
    )


def point_cloud(image: DepthImage, info: CameraInfo, min_returns: float = 0.0) -> Points:
    """Every return as a point [m] in the frame of ``info.pose`` (``system_ref_frame``), shape
    (n, 3), in the image's row-major pixel order.

    Raises :class:`DepthImageError` for an image that does not match ``info``, and
    :class:`NoReturnsError` when fewer than ``min_returns`` [fraction of the pixels] return
    (the camera points away, or everything is nearer than ``min_range``).
    """
    depth = depth_array(image, info).ravel()
    seen = np.flatnonzero(depth)
    if seen.size < min_returns * depth.size:
        raise NoReturnsError(
            f"the depth image has returns in {seen.size} of {depth.size} pixels: the camera sees "
            f"nothing between {info.min_range} and {info.max_range} m (pointed away, or "
            "everything too near)"
        )
    z = depth[seen].astype(np.float64) * info.depth_scale
    pose = tf.from_pose(info.pose.pose)
    rotation = tuple(float(r) for r in pose[:3, :3].ravel())
    directions = _directions(info.width, info.height, info.fx, info.fy, info.cx, info.cy, rotation)
    points = np.take(directions, seen, axis=0)  # (a row gather ~4 x faster than [seen])
    points *= z[:, None]
    points += pose[:3, 3]
    return points

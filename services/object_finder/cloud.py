"""Depth image → point cloud in ``system_ref_frame``: the shared pinhole deprojection
(:mod:`objectgrabber.depth_cloud`) with object_finder's errors and its fewest returns."""

from __future__ import annotations

from objectgrabber import depth_cloud
from objectgrabber.depth_cloud import Points, camera_key
from schemas.camera import CameraInfo, DepthImage
from services.object_finder.errors import BadImageError, BlindCameraError

__all__ = ["MIN_RETURNS", "Points", "camera_key", "point_cloud"]

#: Fewest returns [fraction of the pixels] an image needs to be worth looking at.
MIN_RETURNS = 0.01


def point_cloud(image: DepthImage, info: CameraInfo) -> Points:
    """Every return as a point [m] in ``system_ref_frame``, shape (n, 3).

    Raises :class:`BlindCameraError` when fewer than :data:`MIN_RETURNS` of the pixels return
    (the camera points away, or everything is nearer than ``min_range``), and
    :class:`BadImageError` for an image whose size or encoding does not match ``info``.
    """
    try:
        return depth_cloud.point_cloud(image, info, MIN_RETURNS)
    except depth_cloud.NoReturnsError as exc:
        raise BlindCameraError(str(exc)) from exc
    except depth_cloud.DepthImageError as exc:
        raise BadImageError(str(exc)) from exc

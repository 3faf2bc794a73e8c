"""Depth camera messages (``camera/info``, ``camera/depth``): a fixed camera of the world file.

The optical frame has z forward along the optical axis, x right and y down in the image.
"""

from __future__ import annotations

import msgspec

from schemas.geometry import Finite, PoseStamped

#: The name of the camera's optical frame.
OPTICAL_FRAME = "camera_optical_frame"
#: The depth image's pixel encoding: unsigned 16-bit, one channel, little-endian.
DEPTH_ENCODING = "16UC1"


class CameraInfoRequest(msgspec.Struct, forbid_unknown_fields=True):
    """``camera/info`` request (no fields)."""


class CameraInfo(msgspec.Struct):
    """The camera model: image size and pinhole intrinsics [px], depth unit [m], range [m] along
    the optical axis and the optical frame's pose in ``system_ref_frame``."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    depth_scale: float
    min_range: float
    max_range: float
    pose: PoseStamped
    frame_id: str = OPTICAL_FRAME


class DepthRequest(msgspec.Struct, forbid_unknown_fields=True):
    """``camera/depth`` request: ``with_rgb`` adds a colour picture (PNG) from the same view."""

    with_rgb: bool = False


class ImageHeader(msgspec.Struct):
    """The frame an image is taken in and its time stamp [s, simulated]."""

    frame_id: str
    stamp: Finite


class DepthImage(msgspec.Struct):
    """A depth image: ``height`` rows of ``width`` uint16 little-endian depths along the optical
    axis (row-major) in units of ``camera/info``'s ``depth_scale`` [m]; 0 = no return."""

    header: ImageHeader
    width: int
    height: int
    depth: bytes
    encoding: str = DEPTH_ENCODING
    rgb_png: bytes = b""

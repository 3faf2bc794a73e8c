"""The world file's depth camera: TinyRenderer depth (headless, CPU) with a Kinect's axial noise.

:meth:`DepthCamera.capture` renders (PyBullet's client is not thread-safe: call it under the
world's lock, it costs the render only); :meth:`DepthCamera.encode` linearises the depth buffer,
adds the seeded noise, quantises and packs it (outside the lock). The floor plane (z = 0) is not
rasterised but intersected with every pixel's ray: the large textured plane was 45 % of the render
time (docs/perception.md). Depth is z along the optical
axis in units of :attr:`DepthCamera.depth_scale` [m]; 0 = no return (nearer than ``min_range``,
farther than ``max_range``, or nothing there). See docs/perception.md.
"""

from __future__ import annotations

import io
import math
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from PIL import Image

from objectgrabber import transforms as tf
from robots.world_file import CameraSpec
from services.executor.bullet import pybullet

#: Near clipping plane [m]: well inside ``min_range``, so that a too-near body hides what is
#: behind it (and reads 0) instead of being clipped away.
NEAR_PLANE = 0.02


@dataclass
class Capture:
    """What the renderer returned: the OpenGL depth buffer (0–1) and, if asked, RGBA pixels."""

    buffer: NDArray[np.float32]
    rgba: NDArray[np.uint8] | None
    stamp: float
    with_floor: bool


class DepthCamera:
    """A fixed pinhole depth camera (fx = fy, principal point at the image centre)."""

    def __init__(self, spec: CameraSpec, fleet: str) -> None:
        self.spec = spec
        self.pose = tf.look_at(spec.eye, spec.target)  # optical frame in world
        self.far_plane = spec.max_range * 1.25
        self.depth_scale = spec.noise.quantum
        seed = zlib.crc32(fleet.encode()) ^ spec.noise.seed
        self._rng = np.random.default_rng(seed)
        up = -self.pose[:3, 1]  # the optical frame's y is down in the image
        self._view = _view_matrix(spec.eye, spec.target, up)
        fov = math.degrees(2.0 * math.atan(spec.height / (2.0 * spec.focal)))
        self._projection = pybullet().computeProjectionMatrixFOV(
            fov, spec.width / spec.height, NEAR_PLANE, self.far_plane
        )
        self._floor_depth = self._plane_depth()

    def _plane_depth(self) -> NDArray[np.float64]:
        """Depth [m] of the floor z = 0 along each pixel's ray (inf where the ray misses it)."""
        u, v = np.meshgrid(np.arange(self.spec.width), np.arange(self.spec.height))
        rays = np.stack(
            [(u - self.cx) / self.spec.focal, (v - self.cy) / self.spec.focal, np.ones(u.shape)],
            axis=-1,
        )
        rise = rays @ self.pose[2, :3]  # the rays' world z per unit of depth
        eye_z = self.pose[2, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.where(rise < -1e-9, -eye_z / rise, np.inf)
        return np.where(depth > 0.0, depth, np.inf)

    @property
    def cx(self) -> float:
        """Principal point column [px], pixel centres at integer columns. Measured: TinyRenderer
        samples half a pixel off a centred pinhole's (width − 1) / 2, which put the block 1.0 mm
        off along the image's x; width / 2 fits it to 0.1 mm."""
        return self.spec.width / 2.0

    @property
    def cy(self) -> float:
        """Principal point row [px], measured as :attr:`cx`: (height − 1) / 2 put the table
        0.7 mm high; height / 2 − 1 fits it to a few µm without noise."""
        return self.spec.height / 2.0 - 1.0

    def capture(
        self, client: Any, stamp: float, with_rgb: bool = False, floor: int | None = None
    ) -> Capture:
        """Render the depth buffer (and the colours, if asked) of ``client``'s world; the
        ``floor`` body (a plane at z = 0) is hidden and added analytically to the depth."""
        p = pybullet()
        width, height = self.spec.width, self.spec.height
        flags = p.ER_NO_SEGMENTATION_MASK
        hide = floor is not None and not with_rgb
        if hide:
            client.changeVisualShape(floor, -1, rgbaColor=[1.0, 1.0, 1.0, 0.0])
        try:
            _, _, rgba, depth, _ = client.getCameraImage(
                width,
                height,
                self._view,
                self._projection,
                renderer=p.ER_TINY_RENDERER,
                shadow=0,
                flags=flags,
            )
        finally:
            if hide:
                client.changeVisualShape(floor, -1, rgbaColor=[1.0, 1.0, 1.0, 1.0])
        buffer = np.asarray(depth, dtype=np.float32).reshape(height, width)
        pixels = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4) if with_rgb else None
        return Capture(buffer, pixels, stamp, with_floor=hide)

    def depth_metres(self, capture: Capture) -> NDArray[np.float64]:
        """True depth along the optical axis [m] per pixel, 0 where out of range (no noise)."""
        near, far = NEAR_PLANE, self.far_plane
        z = far * near / (far - (far - near) * capture.buffer.astype(np.float64))
        if capture.with_floor:
            z = np.minimum(np.where(capture.buffer >= 1.0, np.inf, z), self._floor_depth)
        z[(z < self.spec.min_range) | (z > self.spec.max_range)] = 0.0
        return z

    def encode(self, capture: Capture) -> tuple[bytes, bytes]:
        """The noisy, quantised depth image as uint16 little-endian bytes, and the PNG (or b"")."""
        z = self.depth_metres(capture)
        seen = z > 0.0
        noise = self.spec.noise
        sigma = noise.sigma_base + noise.sigma_quadratic * (z[seen] - noise.z_offset) ** 2
        noisy = z[seen] + self._rng.normal(0.0, 1.0, sigma.shape) * sigma
        units = np.zeros(z.shape, dtype=np.int64)
        units[seen] = np.rint(noisy / noise.quantum)
        low = math.ceil(self.spec.min_range / noise.quantum)
        high = math.floor(self.spec.max_range / noise.quantum)
        units[(units < low) | (units > high)] = 0
        depth = units.astype("<u2").tobytes()
        if capture.rgba is None:
            return depth, b""
        buffer = io.BytesIO()
        Image.fromarray(capture.rgba[:, :, :3]).save(buffer, format="PNG")
        return depth, buffer.getvalue()


def _view_matrix(eye: Any, target: Any, up: NDArray[np.float64]) -> Any:
    return pybullet().computeViewMatrix(list(eye), list(target), up.tolist())

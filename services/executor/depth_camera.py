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
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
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
#: Pixels around the moving bodies' projected bounding boxes rendered again each capture.
WINDOW_MARGIN = 2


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
        self._still: _Layer | None = None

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
        self,
        client: Any,
        stamp: float,
        with_rgb: bool = False,
        floor: int | None = None,
        still: Sequence[int] = (),
        moving: Sequence[int] = (),
    ) -> Capture:
        """Render the depth buffer (and the colours, if asked) of ``client``'s world; the
        ``floor`` body (a plane at z = 0) is hidden and added analytically to the depth.

        With ``still`` bodies (the robot, static models) and ``moving`` ones (the models that
        move), a depth-only capture keeps the still bodies' depth from the last capture in which
        none of them moved, and renders only the window of pixels where the moving bodies'
        bounding boxes project, without the still bodies that can be hidden; the two are
        merged by nearest depth (exact: a z-buffer is a per-pixel minimum)."""
        if with_rgb or not still:
            return self._capture_all(client, stamp, with_rgb, floor)
        hidable = [b for b in moving if _uniform_links(client, b)]
        if len(hidable) != len(moving):
            return self._capture_all(client, stamp, with_rgb, floor)
        key = _state(client, still)
        cached = self._still
        if cached is None or len(cached.key) != len(key) or np.abs(cached.key - key).max() > 1e-6:
            with _hidden(client, [floor, *moving] if floor is not None else moving):
                depth = self._render(client, (0, 0, self.spec.width, self.spec.height))
            cached = self._still = _Layer(key, depth)
        window = self._window(client, moving)
        buffer = cached.depth.copy()
        if window is not None:
            hide = [b for b in still if _uniform_links(client, b)]
            if floor is not None:
                hide.append(floor)
            with _hidden(client, hide):
                part = self._render(client, window)
            u0, v0, u1, v1 = window
            np.minimum(buffer[v0:v1, u0:u1], part, out=buffer[v0:v1, u0:u1])
        return Capture(buffer, None, stamp, with_floor=floor is not None)

    def _capture_all(self, client: Any, stamp: float, with_rgb: bool, floor: int | None) -> Capture:
        """One render of everything (the colours too, if asked)."""
        p = pybullet()
        width, height = self.spec.width, self.spec.height
        hide = floor is not None and not with_rgb
        with _hidden(client, [floor] if hide and floor is not None else []):
            _, _, rgba, depth, _ = client.getCameraImage(
                width,
                height,
                self._view,
                self._projection,
                renderer=p.ER_TINY_RENDERER,
                shadow=0,
                flags=p.ER_NO_SEGMENTATION_MASK,
            )
        buffer = np.asarray(depth, dtype=np.float32).reshape(height, width)
        pixels = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4) if with_rgb else None
        return Capture(buffer, pixels, stamp, with_floor=hide)

    def _render(self, client: Any, window: tuple[int, int, int, int]) -> NDArray[np.float32]:
        """The depth buffer of the pixels [u0, u1) × [v0, v1) of ``window`` (an off-centre
        frustum at the full image's pixel pitch)."""
        p = pybullet()
        u0, v0, u1, v1 = window
        width, height = self.spec.width, self.spec.height
        top = NEAR_PLANE * height / (2.0 * self.spec.focal)
        right = top * width / height
        projection = p.computeProjectionMatrix(
            -right + 2.0 * right * u0 / width,
            -right + 2.0 * right * u1 / width,
            top - 2.0 * top * v1 / height,
            top - 2.0 * top * v0 / height,
            NEAR_PLANE,
            self.far_plane,
        )
        _, _, _, depth, _ = client.getCameraImage(
            u1 - u0,
            v1 - v0,
            self._view,
            projection,
            renderer=p.ER_TINY_RENDERER,
            shadow=0,
            flags=p.ER_NO_SEGMENTATION_MASK,
        )
        return np.asarray(depth, dtype=np.float32).reshape(v1 - v0, u1 - u0)

    def _window(self, client: Any, bodies: Sequence[int]) -> tuple[int, int, int, int] | None:
        """The pixels (u0, v0, u1, v1) where the bodies' bounding boxes project, a margin of
        :data:`WINDOW_MARGIN` px around; the whole image when one is behind the camera; None
        when none is in view."""
        width, height = self.spec.width, self.spec.height
        corners = []
        for body in bodies:
            for link in range(-1, client.getNumJoints(body)):
                low, high = client.getAABB(body, link)
                box = np.array([low, high])
                corners.append(np.array(np.meshgrid(*box.T)).reshape(3, -1).T)
        if not corners:
            return None
        world = np.concatenate(corners)
        camera = (world - self.pose[:3, 3]) @ self.pose[:3, :3]
        if (camera[:, 2] < NEAR_PLANE).any():
            return 0, 0, width, height
        u = self.spec.focal * camera[:, 0] / camera[:, 2] + self.cx
        v = self.spec.focal * camera[:, 1] / camera[:, 2] + self.cy
        u0 = max(0, math.floor(u.min()) - WINDOW_MARGIN)
        v0 = max(0, math.floor(v.min()) - WINDOW_MARGIN)
        u1 = min(width, math.ceil(u.max()) + WINDOW_MARGIN + 1)
        v1 = min(height, math.ceil(v.max()) + WINDOW_MARGIN + 1)
        if u0 >= u1 or v0 >= v1:
            return None
        return u0, v0, u1, v1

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


@dataclass
class _Layer:
    """The still bodies' depth buffer and their state (:func:`_state`) when it was rendered."""

    key: NDArray[np.float64]
    depth: NDArray[np.float32]


def _state(client: Any, bodies: Sequence[int]) -> NDArray[np.float64]:
    """What places the bodies' links: each base pose and joint positions [m, rad]."""
    values: list[float] = []
    for body in bodies:
        position, orientation = client.getBasePositionAndOrientation(body)
        values += [body, *position, *orientation]
        joints = client.getNumJoints(body)
        if joints:
            values += [state[0] for state in client.getJointStates(body, range(joints))]
    return np.array(values)


def _uniform_links(client: Any, body: int) -> bool:
    """Whether every link of ``body`` has one colour on all its visual shapes: PyBullet sets a
    link's colour on all its shapes at once, so only such a body can be hidden and restored."""
    colours: dict[int, tuple[float, ...]] = {}
    for shape in client.getVisualShapeData(body):
        if colours.setdefault(shape[1], tuple(shape[7])) != tuple(shape[7]):
            return False
    return True


@contextmanager
def _hidden(client: Any, bodies: Sequence[int]) -> Iterator[None]:
    """The bodies made transparent (TinyRenderer skips them) and their colours restored."""
    saved = []
    for body in bodies:
        for link, rgba in {s[1]: tuple(s[7]) for s in client.getVisualShapeData(body)}.items():
            saved.append((body, link, rgba))
            client.changeVisualShape(body, link, rgbaColor=[*rgba[:3], 0.0])
    try:
        yield
    finally:
        for body, link, rgba in saved:
            client.changeVisualShape(body, link, rgbaColor=list(rgba))


def _view_matrix(eye: Any, target: Any, up: NDArray[np.float64]) -> Any:
    return pybullet().computeViewMatrix(list(eye), list(target), up.tolist())

"""The depth camera's point cloud, on request: one image from ``camera/depth``, in ``world``.

:class:`CloudSource` asks the fleet's ``camera/info`` and ``camera/depth`` (docs/perception.md)
for one image, deprojects it with the shared pinhole model (:mod:`objectgrabber.depth_cloud`)
into ``system_ref_frame``, turns it into ``world`` through the robot's static frames, keeps
every k-th return so that at most :data:`MAX_POINTS` remain, and colours each point by its
height.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import msgspec
import numpy as np
import zenoh
from numpy.typing import NDArray

from objectgrabber import depth_cloud
from objectgrabber.bus.errors import BusError, NoServiceError, ServiceError
from objectgrabber.bus.service import ServiceClient
from objectgrabber.frame_tree import FrameTreeError
from objectgrabber.transforms import Matrix
from objectgrabber.viewer.errors import ViewerCameraError
from schemas import keys
from schemas.camera import CameraInfo, CameraInfoRequest, DepthImage, DepthRequest

#: Most points drawn: a VGA image has 307 200 pixels; every k-th return is kept below this.
MAX_POINTS = 60_000
#: Longest wait for one depth image or the camera's info [s] (a render takes ~0.1-0.3 s).
CLOUD_TIMEOUT = 10.0
#: Height colour map, low to high (RGB 0-1): blue, cyan, green, yellow, red.
HEIGHT_STOPS = (
    (0.15, 0.25, 0.85),
    (0.1, 0.75, 0.9),
    (0.2, 0.8, 0.3),
    (0.95, 0.85, 0.15),
    (0.9, 0.2, 0.1),
)
#: Percentiles of the points' heights mapped to the map's ends (outliers do not stretch it).
HEIGHT_RANGE = (1.0, 99.5)

#: The pose of a frame in ``world`` (4×4), given the frame's name.
WorldLookup = Callable[[str], Matrix]
#: What Zenoh replies, as an error, to a query whose queryable has not answered in time.
ZENOH_TIMEOUT = "Timeout"
#: Shortest time between two periodic clouds [s] (each costs the executor a render).
MIN_PERIOD = 0.5


@dataclass(frozen=True)
class CloudSettings:
    """When to draw the point cloud: at start, on request from the page, and every ``every``
    [s] if given; ``timeout`` [s] bounds each depth request."""

    every: float | None = None
    timeout: float = CLOUD_TIMEOUT
    most: int = MAX_POINTS


@dataclass(frozen=True)
class Cloud:
    """One depth image as points: ``points`` (n, 3) float32 [m] in ``world``, ``colours``
    (n, 3) uint8 by height; ``returns`` pixels returned, of which every ``step``-th is kept."""

    points: NDArray[np.float32]
    colours: NDArray[np.uint8]
    returns: int
    step: int
    stamp: float
    heights: tuple[float, float]
    #: Seconds spent: ``depth`` (camera/info and camera/depth, request to reply) and
    #: ``deproject`` (pixels to coloured points in world).
    seconds: dict[str, float] = field(default_factory=dict)


def subsample(points: NDArray[np.float64], most: int) -> tuple[NDArray[np.float64], int]:
    """Every k-th point, the smallest k that leaves at most ``most``; returns (points, k)."""
    step = max(1, math.ceil(len(points) / max(most, 1)))
    return points[::step], step


def height_colours(z: NDArray[np.float64]) -> tuple[NDArray[np.uint8], tuple[float, float]]:
    """A colour [0-255] per height ``z`` [m] on :data:`HEIGHT_STOPS`, from the
    :data:`HEIGHT_RANGE` percentiles of ``z`` (returned as (low, high) [m])."""
    if len(z) == 0:
        return np.zeros((0, 3), dtype=np.uint8), (0.0, 0.0)
    low, high = (float(v) for v in np.percentile(z, HEIGHT_RANGE))
    t = np.clip((z - low) / max(high - low, 1e-6), 0.0, 1.0)
    stops = np.asarray(HEIGHT_STOPS)
    at = np.linspace(0.0, 1.0, len(stops))
    rgb = np.column_stack([np.interp(t, at, stops[:, c]) for c in range(3)])
    return np.round(rgb * 255.0).astype(np.uint8), (low, high)


def to_cloud(
    image: DepthImage, info: CameraInfo, frame_in_world: Matrix, most: int = MAX_POINTS
) -> Cloud:
    """``image`` as at most ``most`` coloured points in ``world``; ``frame_in_world`` is the
    pose of ``info.pose``'s frame in ``world``. Raises :class:`ViewerCameraError` for an image
    that does not match ``info``."""
    try:
        points = depth_cloud.point_cloud(image, info)
    except depth_cloud.DepthCloudError as exc:
        raise ViewerCameraError(f"{keys.CAMERA_DEPTH} sent {exc}") from exc
    kept, step = subsample(points, most)
    world = kept @ frame_in_world[:3, :3].T + frame_in_world[:3, 3]
    colours, heights = height_colours(world[:, 2])
    return Cloud(world.astype(np.float32), colours, len(points), step, image.header.stamp, heights)


class CloudSource:
    """Asks fleet ``fleet``'s depth camera for one image at a time and makes it a :class:`Cloud`."""

    def __init__(
        self,
        session: zenoh.Session,
        fleet: str,
        in_world: WorldLookup,
        *,
        timeout: float = CLOUD_TIMEOUT,
        most: int = MAX_POINTS,
    ) -> None:
        self._info = ServiceClient[CameraInfo](
            session, keys.service_key(fleet, keys.CAMERA_INFO), CameraInfo, timeout=timeout
        )
        self._depth = ServiceClient[DepthImage](
            session, keys.service_key(fleet, keys.CAMERA_DEPTH), DepthImage, timeout=timeout
        )
        self._in_world = in_world
        self._most = most
        self._timeout = timeout

    def fetch(self) -> Cloud:
        """One depth image as a cloud; :class:`ViewerCameraError` when the camera does not
        answer in time, answers with an error, or sends an image that does not fit its info."""
        started = time.perf_counter()
        try:
            pending = self._info.request(CameraInfoRequest())
            image = self._depth.call(DepthRequest())
            info = pending.result()
        except NoServiceError as exc:
            raise ViewerCameraError(
                f"no depth image: nothing answered on {exc.key!r} (is the fleet up, and does "
                "the world it was started with have a [camera]?)"
            ) from exc
        except ServiceError as exc:
            if exc.message != ZENOH_TIMEOUT:
                raise ViewerCameraError(f"no depth image: {exc}") from exc
            raise ViewerCameraError(
                f"no depth image: the camera did not answer in {self._timeout:g} s (a busy "
                "executor? --cloud-timeout sets the wait)"
            ) from exc
        except BusError as exc:
            raise ViewerCameraError(f"no depth image: {exc}") from exc
        except msgspec.MsgspecError as exc:
            raise ViewerCameraError(f"no depth image: an undecodable reply: {exc}") from exc
        received = time.perf_counter()
        frame = info.pose.header.frame_id
        try:
            frame_in_world = self._in_world(frame)
        except FrameTreeError as exc:
            raise ViewerCameraError(
                f"camera/info's frame {frame!r} is not in world: {exc}"
            ) from exc
        cloud = to_cloud(image, info, frame_in_world, self._most)
        cloud.seconds.update(depth=received - started, deproject=time.perf_counter() - received)
        return cloud

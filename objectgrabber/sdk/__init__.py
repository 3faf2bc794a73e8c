"""The Python SDK: typed clients of every layer of a fleet.

>>> from objectgrabber.sdk import connect, ObjectGrabber, object_pose
"""

from __future__ import annotations

from collections.abc import Sequence

import zenoh

from objectgrabber.bus.session import open_client
from objectgrabber.sdk.coordinator import Coordinator
from objectgrabber.sdk.errors import ManipFailed, MotionFailed, TaskFailed
from objectgrabber.sdk.object_finder import ObjectFinder
from objectgrabber.sdk.object_grabber import ObjectGrabber
from objectgrabber.sdk.sim import HardwareClient, SimClient
from schemas.geometry import Header, PoseStamped


def connect(endpoints: Sequence[str] | None = None) -> zenoh.Session:
    """A client session to the router (default ``$GRABBER_ZENOH_CONNECT`` or 127.0.0.1:7447)."""
    return open_client(endpoints)


def object_pose(
    x: float, y: float, z: float, yaw: float = 0.0, frame_id: str = "system_ref_frame"
) -> PoseStamped:
    """An object pose at (x, y, z) [m] with ``yaw`` [rad] about z, in ``frame_id``."""
    from objectgrabber.transforms import yaw_pose  # pinocchio: imported only when needed

    return PoseStamped(yaw_pose(x, y, z, yaw), Header(frame_id))


__all__ = [
    "Coordinator",
    "HardwareClient",
    "ManipFailed",
    "MotionFailed",
    "ObjectFinder",
    "ObjectGrabber",
    "SimClient",
    "TaskFailed",
    "connect",
    "object_pose",
]

"""Typed client of the object finder (``object_finder``) and the depth camera it looks through."""

from __future__ import annotations

import zenoh

from objectgrabber.bus.service import ServiceClient
from schemas import keys
from schemas.camera import CameraInfo, CameraInfoRequest, DepthImage, DepthRequest
from schemas.codes import FindCode, ObjectId
from schemas.object_finder import FindReply, FindRequest, FoundObject


class ObjectFinder:
    """Ask where catalogue objects, or the table surface, are (poses in ``system_ref_frame``).

    >>> finder = ObjectFinder(session, "ur10")
    >>> block = finder.find(1000)          # FindReply; block.found_object_code == 1 when seen
    >>> finder.surface_height()            # 0.775 [m], or None when no surface is seen
    """

    def __init__(self, session: zenoh.Session, fleet: str, timeout: float = 10.0) -> None:
        self._find = ServiceClient[FindReply](
            session, keys.service_key(fleet, keys.OBJECT_FINDER), FindReply, timeout=timeout
        )
        self._info = ServiceClient[CameraInfo](
            session, keys.service_key(fleet, keys.CAMERA_INFO), CameraInfo, timeout=timeout
        )
        self._depth = ServiceClient[DepthImage](
            session, keys.service_key(fleet, keys.CAMERA_DEPTH), DepthImage, timeout=timeout
        )

    def find(self, object_id: int, surface_ht: float | None = None) -> FindReply:
        """Find ``object_id`` (0: every catalogue object, 1002: the table surface), on the
        surface nearest ``surface_ht`` [m] if given. ServiceError ``no_depth`` when the camera
        sees nothing, ``unavailable`` when the executor's camera does not answer."""
        return self._find.call(FindRequest(object_id, surface_ht))

    def objects(self, object_id: int = 0) -> list[FoundObject]:
        """Every object of ``object_id`` (0: of any id) resting on the surface, best fit first."""
        reply = self.find(object_id)
        return reply.objects if reply.found_object_code == FindCode.OBJECT_FOUND else []

    def surface_height(self, near: float | None = None) -> float | None:
        """Height of the support surface [m] (the one nearest ``near`` if given), or None."""
        reply = self.find(int(ObjectId.TABLE_SURFACE), near)
        return reply.surface_ht if reply.found_object_code == FindCode.OBJECT_FOUND else None

    def camera_info(self) -> CameraInfo:
        """The depth camera's model and pose."""
        return self._info.call(CameraInfoRequest())

    def depth_image(self, with_rgb: bool = False) -> DepthImage:
        """One depth image (and a colour picture, if asked)."""
        return self._depth.call(DepthRequest(with_rgb))

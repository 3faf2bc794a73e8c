"""Typed client of the grasp-knowledge service (``manip_query``)."""

from __future__ import annotations

import zenoh

from objectgrabber.bus.service import ServiceClient
from schemas import keys
from schemas.codes import QueryCode
from schemas.geometry import Pose
from schemas.manip_query import ManipQueryReply, ManipQueryRequest


class ManipQueryClient:
    """Ask which strategies and key poses (object frame in the gripper frame) a gripper has."""

    def __init__(self, session: zenoh.Session, fleet: str, timeout: float = 5.0) -> None:
        self._client = ServiceClient[ManipQueryReply](
            session, keys.service_key(fleet, keys.MANIP_QUERY), ManipQueryReply, timeout=timeout
        )

    def query(self, request: ManipQueryRequest) -> ManipQueryReply:
        """Any question; ServiceError unknown_object, unknown_gripper or invalid_request."""
        return self._client.call(request)

    def grasp_strategies(self, object_id: int, gripper_id: int) -> list[int]:
        """Grasp strategies, preferred first (empty when there is none)."""
        req = ManipQueryRequest(object_id, gripper_id, QueryCode.GRASP_STRATEGY_OPTIONS_QUERY)
        return self.query(req).grasp_strategy_options

    def poses(
        self, object_id: int, gripper_id: int, query_code: QueryCode, grasp_option: int = 0
    ) -> list[Pose]:
        """Pose options for GET_GRASP/APPROACH/DEPART_POSE_TRANSFORMS (index-aligned)."""
        req = ManipQueryRequest(object_id, gripper_id, int(query_code), grasp_option)
        return self.query(req).gripper_pose_options

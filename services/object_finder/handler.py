"""object_finder's request handler: a find request → the executor's camera image → the finder
(:mod:`.finder`), with the structured errors of what can fail on the way (no camera, a blind or
malformed image, no joint state to tell the robot from the objects). Its collaborators are
given, so that it runs without a bus (tests/test_object_finder_units.py)."""

from __future__ import annotations

import logging
import time
from typing import Any, Protocol

import numpy as np

from objectgrabber.bus.errors import BusError, ServiceError
from schemas import keys
from schemas.camera import CameraInfo, CameraInfoRequest, DepthImage, DepthRequest
from schemas.codes import ErrorCode
from schemas.object_finder import FindReply, FindRequest
from schemas.trajectory import JointState
from services.object_finder.cloud import camera_key, point_cloud
from services.object_finder.errors import BadImageError, BlindCameraError
from services.object_finder.finder import ObjectFinder
from services.object_finder.self_filter import SelfFilter, nearest_state

log = logging.getLogger(keys.OBJECT_FINDER)


class PendingReply(Protocol):
    """A reply on its way (:class:`objectgrabber.bus.service.PendingReply`)."""

    def result(self) -> Any: ...


class Client(Protocol):
    """A service client (:class:`objectgrabber.bus.service.ServiceClient`)."""

    def call(self, request: Any = None) -> Any: ...

    def request(self, request: Any = None) -> PendingReply: ...


class JointStates(Protocol):
    """The newest joint states, oldest first (:class:`objectgrabber.bus.subscriber.
    RecentSubscriber`)."""

    def recent(self) -> list[JointState]: ...


class FindHandler:
    """Answers ``object_finder`` requests from the camera's ``info`` and ``depth`` clients,
    the robot's ``joint_states`` and its self-filter."""

    def __init__(
        self,
        finder: ObjectFinder,
        robot: SelfFilter,
        joint_states: JointStates,
        info: Client,
        depth: Client,
    ) -> None:
        self.finder = finder
        self.robot = robot
        self.joint_states = joint_states
        self.info = info
        self.depth = depth

    def __call__(self, request: FindRequest) -> FindReply:
        """The reply to ``request``; raises :class:`ServiceError` with ``unavailable`` (no
        camera answered, or no joint state arrived), ``no_depth`` (the image has almost no
        returns) or ``internal`` (an image that does not match its camera info)."""
        finder = self.finder
        if not finder.recognises(request.object_id):
            return finder.unrecognised(request.object_id)
        start = time.perf_counter()
        try:
            pending_info = self.info.request(CameraInfoRequest())
            image: DepthImage = self.depth.call(DepthRequest())
            info: CameraInfo = pending_info.result()
        except ServiceError as exc:
            raise ServiceError(ErrorCode.UNAVAILABLE, f"the executor's camera: {exc}") from exc
        except BusError as exc:
            raise ServiceError(ErrorCode.UNAVAILABLE, f"no depth camera answered: {exc}") from exc
        seen = time.perf_counter()
        try:
            points = point_cloud(image, info)
        except BlindCameraError as exc:
            raise ServiceError(ErrorCode.NO_DEPTH, str(exc)) from exc
        except BadImageError as exc:
            raise ServiceError(ErrorCode.INTERNAL, f"{keys.CAMERA_DEPTH} sent {exc}") from exc
        state = nearest_state(self.joint_states.recent(), image.header.stamp)
        if state is None:
            raise ServiceError(
                ErrorCode.UNAVAILABLE,
                f"no {keys.JOINT_STATES} arrived: the robot cannot be told from the objects "
                "(is the executor publishing?)",
            )
        eye = info.pose.pose.position
        robot = self.robot
        reply = finder.find(
            points,
            request.object_id,
            request.surface_ht,
            image.header.stamp,
            np.array([eye.x, eye.y, eye.z]),
            camera_key(info),
            lambda cloud: robot.robot_points(cloud, state),
        )
        log.debug(
            "object %d: image %.0f ms, fit %.0f ms, %d robot points (joints %.3f s from the "
            "image): %s",
            request.object_id,
            1000 * (seen - start),
            1000 * (time.perf_counter() - seen),
            finder.robot_points,
            state.stamp - image.header.stamp,
            reply.message,
        )
        return reply

"""The object finder: ``python -m services.object_finder --fleet F``.

``{"object_id", "surface_ht" = null}`` → ``{"found_object_code", "object_pose", "objects",
"surface_ht", "message"}``: asks the executor's ``camera/info`` and ``camera/depth``, finds the
support surface and the catalogue objects resting on it (docs/perception.md). It knows the
catalogue's shapes and the fleet's robot (its URDF, and its ``joint_states`` to filter its links
out of the image), never the simulator's models.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Callable

import numpy as np

from compose.fleet import FleetSpec
from objectgrabber.bus.errors import BusError, ServiceError
from objectgrabber.bus.node import Node
from robots.catalogue import load_object_catalogue
from robots.spec import load_robot
from schemas import keys
from schemas.camera import CameraInfo, CameraInfoRequest, DepthImage, DepthRequest
from schemas.codes import ErrorCode
from schemas.object_finder import FindReply, FindRequest
from schemas.trajectory import JointState
from services.object_finder.cloud import camera_key, point_cloud
from services.object_finder.clusters import WARM_UP
from services.object_finder.config import load_config
from services.object_finder.errors import BadImageError, BlindCameraError
from services.object_finder.finder import ObjectFinder
from services.object_finder.self_filter import SelfFilter, nearest_state
from services.runtime import run_node

log = logging.getLogger(keys.OBJECT_FINDER)

#: How long a depth image may take to arrive [s].
DEPTH_TIMEOUT = 10.0


def setup(node: Node, fleet: FleetSpec, args: argparse.Namespace) -> None:
    """Load the catalogue and the tuning, serve ``object_finder``."""
    config = load_config()
    finder = ObjectFinder(load_object_catalogue(), config)
    robot = SelfFilter(load_robot(fleet.robot), config.self_filter.margin)
    joint_states = node.recent_subscriber(keys.JOINT_STATES, JointState, config.self_filter.history)
    warm_ups.append(robot.build)
    info_client = node.client(keys.CAMERA_INFO, CameraInfo, timeout=DEPTH_TIMEOUT)
    depth_client = node.client(keys.CAMERA_DEPTH, DepthImage, timeout=DEPTH_TIMEOUT)

    def handle(request: FindRequest) -> FindReply:
        if not finder.recognises(request.object_id):
            return finder.unrecognised(request.object_id)
        start = time.perf_counter()
        try:
            pending_info = info_client.request(CameraInfoRequest())
            image = depth_client.call(DepthRequest())
            info = pending_info.result()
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
        state = nearest_state(joint_states.recent(), image.header.stamp)
        if state is None:
            raise ServiceError(
                ErrorCode.UNAVAILABLE,
                f"no {keys.JOINT_STATES} arrived: the robot cannot be told from the objects "
                "(is the executor publishing?)",
            )
        eye = info.pose.pose.position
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

    node.service(keys.OBJECT_FINDER, FindRequest, handle, workers=1)


#: What the service loads once ready: scipy's modules, then the robot's model (setup adds it).
warm_ups: list[str | Callable[[], object]] = list(WARM_UP)


def main() -> int:
    """Entry point."""
    return run_node(
        keys.OBJECT_FINDER,
        setup,
        description=__doc__ or "",
        warm_up=warm_ups,
        shared_memory=True,  # it receives the depth images
    )


if __name__ == "__main__":
    sys.exit(main())

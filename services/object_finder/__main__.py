"""The object finder: ``python -m services.object_finder --fleet F``.

``{"object_id", "surface_ht" = null}`` → ``{"found_object_code", "object_pose", "objects",
"surface_ht", "message"}``: asks the executor's ``camera/info`` and ``camera/depth``, finds the
support surface and the catalogue objects resting on it (docs/perception.md). It knows the
catalogue's shapes and the fleet's robot (its URDF, and its ``joint_states`` to filter its links
out of the image), never the simulator's models.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from compose.fleet import FleetSpec
from objectgrabber.bus.node import Node
from robots.catalogue import load_object_catalogue
from robots.spec import load_robot
from schemas import keys
from schemas.camera import CameraInfo, DepthImage
from schemas.object_finder import FindRequest
from schemas.trajectory import JointState
from services.object_finder.clusters import WARM_UP
from services.object_finder.config import load_config
from services.object_finder.finder import ObjectFinder
from services.object_finder.handler import FindHandler
from services.object_finder.self_filter import SelfFilter
from services.runtime import run_node

#: How long a depth image may take to arrive [s].
DEPTH_TIMEOUT = 10.0


def setup(node: Node, fleet: FleetSpec, args: argparse.Namespace) -> None:
    """Load the catalogue and the tuning, serve ``object_finder``."""
    config = load_config()
    finder = ObjectFinder(load_object_catalogue(), config)
    robot = SelfFilter(load_robot(fleet.robot), config.self_filter.margin)
    joint_states = node.recent_subscriber(keys.JOINT_STATES, JointState, config.self_filter.history)
    warm_ups.append(robot.build)
    handle = FindHandler(
        finder,
        robot,
        joint_states,
        node.client(keys.CAMERA_INFO, CameraInfo, timeout=DEPTH_TIMEOUT),
        node.client(keys.CAMERA_DEPTH, DepthImage, timeout=DEPTH_TIMEOUT),
    )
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

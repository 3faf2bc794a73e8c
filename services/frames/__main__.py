"""The frames service: ``python -m services.frames --fleet F``.

Serves the static frame tree of the fleet's robot (``robots/<robot>/robot.toml``):
``{"target_frame", "source_frame"}`` → the pose of ``source_frame`` in ``target_frame``.
"""

from __future__ import annotations

import argparse
import sys

from compose.fleet import FleetSpec
from objectgrabber import transforms as tf
from objectgrabber.bus.errors import ServiceError
from objectgrabber.bus.node import Node
from robots.spec import load_robot
from schemas import keys
from schemas.codes import ErrorCode
from schemas.frames import FrameRequest
from schemas.geometry import Header, TransformStamped
from services.frames.tree import FrameTree, NotConnectedError, UnknownFrameError
from services.runtime import run_node


def handle(tree: FrameTree, request: FrameRequest) -> TransformStamped:
    """Look a transform up, mapping tree errors onto the wire's error codes."""
    try:
        t = tree.lookup(request.target_frame, request.source_frame)
    except UnknownFrameError as exc:
        raise ServiceError(ErrorCode.UNKNOWN_FRAME, str(exc)) from exc
    except NotConnectedError as exc:
        raise ServiceError(ErrorCode.NOT_CONNECTED, str(exc)) from exc
    return TransformStamped(
        header=Header(frame_id=request.target_frame),
        child_frame_id=request.source_frame,
        transform=tf.to_transform(t),
    )


def setup(node: Node, fleet: FleetSpec, args: argparse.Namespace) -> None:
    """Serve the robot's static frames."""
    tree = FrameTree(load_robot(fleet.robot).frames)
    node.service(keys.FRAMES, FrameRequest, lambda req: handle(tree, req))


def main() -> int:
    """Entry point."""
    return run_node(keys.FRAMES, setup, description=__doc__ or "")


if __name__ == "__main__":
    sys.exit(main())

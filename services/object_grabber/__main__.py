"""The object grabber action server: ``python -m services.object_grabber --fleet F``.

Task-level goals (GRAB_OBJECT, DROPOFF_OBJECT, …) on ``grabber/<fleet>/object_grabber``, turned
into key poses (manip_query), gripper commands (gripper) and motions (cart_move). At start-up it
reads ``gripper_id`` from the parameter store and waits for its dependencies, naming any that is
missing; it asks the gripper what it holds before it accepts a goal.
"""

from __future__ import annotations

import argparse
import logging
import sys

from compose.fleet import FleetSpec
from objectgrabber.bus.node import Node
from schemas import keys
from schemas.codes import GrabberReturn, GripperCommand
from schemas.object_grabber import ObjectGrabberGoal, ObjectGrabberResult
from schemas.viewer import KEY_POSES, GoalKeyPoses
from services.object_grabber.layers import Layers
from services.object_grabber.tasks import Grabber
from services.runtime import run_node

log = logging.getLogger(keys.OBJECT_GRABBER)


def setup(node: Node, fleet: FleetSpec, args: argparse.Namespace) -> None:
    """Wait for the layers below, learn what the gripper holds, serve the action."""
    gripper_id = int(node.param("gripper_id", timeout=args.wait))
    node.wait_for_dependencies(timeout=args.wait)
    layers = Layers(node.session, node.fleet, gripper_id)
    holding = layers.gripper(GripperCommand.TEST_GRASP).holding
    log.info("gripper %d is %s", gripper_id, "holding an object" if holding else "empty")
    key_poses = node.publisher(KEY_POSES, GoalKeyPoses)
    grabber = Grabber(layers, key_poses.put)
    node.action_server(
        keys.OBJECT_GRABBER,
        ObjectGrabberGoal,
        grabber.run,
        lambda message: ObjectGrabberResult(GrabberReturn.LOWER_LAYER_UNAVAILABLE, message),
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Service-specific options."""
    parser.add_argument(
        "--wait", type=float, default=60.0, help="longest wait for dependencies at start-up [s]"
    )


def main() -> int:
    """Entry point."""
    return run_node(
        keys.OBJECT_GRABBER, setup, description=__doc__ or "", add_arguments=add_arguments
    )


if __name__ == "__main__":
    sys.exit(main())

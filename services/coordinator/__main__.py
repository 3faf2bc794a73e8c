"""The coordinator action server: ``python -m services.coordinator --fleet F``.

ManipTask goals on ``grabber/<fleet>/coordinator``: find an object by its ID (object_finder),
grab it, drop it off or stack it (object_grabber), look again and say where it ended. One goal
at a time; a second is refused ``busy``. It knows no robot and no gripper.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys

from compose.fleet import FleetSpec
from objectgrabber.bus.node import Node
from robots.catalogue import CatalogueError, load_object_catalogue
from schemas import keys
from schemas.codes import ManipReturn
from schemas.coordinator import CoordinatorGoal, CoordinatorResult
from services.coordinator.layers import CellLayers
from services.coordinator.tasks import Coordinator, Tolerances
from services.runtime import run_node

log = logging.getLogger(keys.COORDINATOR)


def setup(node: Node, fleet: FleetSpec, args: argparse.Namespace) -> None:
    """Load the object catalogue, wait for the layers below, serve the action."""
    try:
        objects = load_object_catalogue()
    except CatalogueError as exc:
        raise SystemExit(f"coordinator: {exc}") from exc
    tolerances = Tolerances(
        position=args.position_tolerance,
        height=args.height_tolerance,
        yaw=math.radians(args.yaw_tolerance),
    )
    node.wait_for_dependencies(timeout=args.wait)
    coordinator = Coordinator(CellLayers(node.session, node.fleet), objects, tolerances)
    node.action_server(
        keys.COORDINATOR,
        CoordinatorGoal,
        coordinator.run,
        lambda message: CoordinatorResult(int(ManipReturn.ABORTED), message=message),
        code_field="manip_return_code",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Service-specific options."""
    defaults = Tolerances()
    parser.add_argument(
        "--wait", type=float, default=60.0, help="longest wait for dependencies at start-up [s]"
    )
    parser.add_argument(
        "--position-tolerance",
        type=float,
        default=defaults.position,
        help=f"largest horizontal placement error [m] (default {defaults.position})",
    )
    parser.add_argument(
        "--height-tolerance",
        type=float,
        default=defaults.height,
        help=f"largest placement error in height [m] (default {defaults.height})",
    )
    parser.add_argument(
        "--yaw-tolerance",
        type=float,
        default=math.degrees(defaults.yaw),
        help=f"largest yaw error [deg] (default {math.degrees(defaults.yaw):.0f})",
    )


def main() -> int:
    """Entry point."""
    return run_node(keys.COORDINATOR, setup, description=__doc__ or "", add_arguments=add_arguments)


if __name__ == "__main__":
    sys.exit(main())

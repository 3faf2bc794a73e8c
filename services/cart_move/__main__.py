"""The cart_move action server: ``python -m services.cart_move --fleet F``.

One generic Cartesian-motion server, robot-aware only through ``robots/<robot>/``: IK with placo,
straight-line paths, ruckig timing, collision checks against the live world, execution through
the executor's ``follow_joint_trajectory`` (bounded in simulated time).
"""

from __future__ import annotations

import argparse
import sys

from compose.fleet import FleetSpec
from objectgrabber.bus.node import Node
from objectgrabber.sdk.sim import HardwareClient, SimClient
from robots.spec import load_robot
from schemas import keys
from schemas.cart_move import CartMoveGoal, CartMoveResult
from schemas.codes import CartReturn
from services.cart_move import cartesian_path
from services.cart_move.collision import CollisionChecker
from services.cart_move.kinematics import arm_kinematics
from services.cart_move.planner import MotionPlanner
from services.cart_move.scene import Scene
from services.cart_move.server import CartMoveServer
from services.runtime import run_node


def setup(node: Node, fleet: FleetSpec, args: argparse.Namespace) -> None:
    """Load the robot's kinematics and collision model, wait for the executor, serve."""
    spec = load_robot(fleet.robot)
    checker = None if args.no_collisions else CollisionChecker(spec)
    planner = MotionPlanner(arm_kinematics(fleet.robot), checker)
    node.wait_for_dependencies(timeout=args.wait)
    scene = Scene(
        fleet.world,
        SimClient(node.session, node.fleet),
        HardwareClient(node.session, node.fleet),
        fleet.robot,
    )
    server = CartMoveServer(node, planner, scene)
    server.wait_for_joints(timeout=args.wait)
    node.action_server(
        keys.CART_MOVE,
        CartMoveGoal,
        server.run,
        lambda message: CartMoveResult(CartReturn.PATH_NOT_VALID, message),
        one_at_a_time=False,
        accept=server.accept,
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """cart_move options."""
    parser.add_argument(
        "--wait",
        type=float,
        default=60.0,
        help="longest wait for the services it depends on (the fleet file's depends) [s]",
    )
    parser.add_argument(
        "--no-collisions",
        action="store_true",
        help="plan without collision checks (debugging only)",
    )


def main() -> int:
    """Entry point."""
    return run_node(
        keys.CART_MOVE,
        setup,
        description=__doc__ or "",
        add_arguments=add_arguments,
        warm_up=cartesian_path.WARM_UP,
    )


if __name__ == "__main__":
    sys.exit(main())

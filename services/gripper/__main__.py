"""The generic gripper service: ``python -m services.gripper --fleet F``.

Reads the fleet's ``gripper_id`` from the parameter store, looks the gripper up in the catalogue
and drives it through the executor's hardware services with the driver for its kind. Answers
``{"cmd_code", "test_upper_val", "test_lower_val"}`` with ``{"success", "holding", "message"}``:

* TEST_PING: the gripper in use; TEST_GRASP: whether something is held (success = holding);
* GRASP / RELEASE: true only if, afterwards, something is / nothing is held;
* GRASP_W_PARAMS: ``test_upper_val`` = the gap to close to [m] (0: fully), ``test_lower_val`` =
  the force cap [N] (0: the hardware's default). Vacuum and passive tools ignore both.
"""

from __future__ import annotations

import argparse
import sys

from compose.fleet import FleetSpec
from objectgrabber.bus.errors import ServiceError
from objectgrabber.bus.node import Node
from objectgrabber.sdk.sim import HardwareClient
from robots.catalogue import GripperSpec, load_gripper_catalogue
from robots.spec import load_robot
from schemas import keys
from schemas.codes import ErrorCode, GripperCommand
from schemas.gripper import GripperReply, GripperRequest
from services.gripper.drivers import GripperDriver, make_driver
from services.runtime import run_node


def handle(driver: GripperDriver, spec: GripperSpec, request: GripperRequest) -> GripperReply:
    """Run one generic gripper command."""
    try:
        code = GripperCommand(request.cmd_code)
    except ValueError:
        known = ", ".join(f"{c.value} {c.name}" for c in GripperCommand)
        raise ServiceError(
            ErrorCode.INVALID_REQUEST, f"unknown cmd_code {request.cmd_code}; known: {known}"
        ) from None
    if code == GripperCommand.TEST_PING:
        state = driver.test_grasp()
        return GripperReply(True, state.holding, f"gripper {spec.id} {spec.name} ({spec.kind})")
    if code == GripperCommand.GRASP:
        return driver.grasp()
    if code == GripperCommand.RELEASE:
        return driver.release()
    if code == GripperCommand.TEST_GRASP:
        return driver.test_grasp()
    gap = request.test_upper_val if request.test_upper_val > 0 else None
    effort = request.test_lower_val if request.test_lower_val > 0 else None
    if (gap is not None and gap < 0) or request.test_lower_val < 0:
        raise ServiceError(
            ErrorCode.INVALID_REQUEST, "test_upper_val / test_lower_val must be >= 0"
        )
    return driver.grasp(gap, effort)


def setup(node: Node, fleet: FleetSpec, args: argparse.Namespace) -> None:
    """Find the fitted gripper and serve the generic commands."""
    gripper_id = int(node.param("gripper_id"))
    catalogue = load_gripper_catalogue()
    if gripper_id not in catalogue:
        raise SystemExit(f"gripper: unknown gripper_id {gripper_id}; known: {catalogue.known()}")
    spec = catalogue[gripper_id]
    node.wait_for_dependencies(timeout=60.0)
    driver = make_driver(
        spec, load_robot(fleet.robot).gripper_hardware, HardwareClient(node.session, node.fleet)
    )
    node.service(keys.GRIPPER, GripperRequest, lambda req: handle(driver, spec, req), workers=1)


def main() -> int:
    """Entry point."""
    return run_node(keys.GRIPPER, setup, description=__doc__ or "")


if __name__ == "__main__":
    sys.exit(main())

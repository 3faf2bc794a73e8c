"""Process level: the generic gripper service for a vacuum, parallel jaws and a passive tool."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from arm_placement import arm_joints, gripper_target, move_joints, place_at_block
from conftest import Bus, latest_joints, run_cli

from objectgrabber.bus.errors import ServiceError
from objectgrabber.bus.service import ServiceClient
from objectgrabber.sdk.gripper import GripperClient
from objectgrabber.sdk.sim import SimClient
from schemas.codes import GripperCommand
from services.cart_move.kinematics import arm_kinematics

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", params=["ur10", "baxter"])
def fleet(request: pytest.FixtureRequest, module_bus: Bus) -> Iterator[tuple[Bus, str]]:
    name = request.param
    procs = [
        module_bus.service("services.params", name),
        module_bus.service("services.executor", name, "--rate", "max", timeout=60),
        module_bus.service("services.gripper", name, timeout=60),
    ]
    yield module_bus, name
    for proc in reversed(procs):
        proc.stop()


def test_nothing_held_and_grasp_on_nothing_fails(fleet: tuple[Bus, str]) -> None:
    bus, name = fleet
    SimClient(bus.session, name).reset()
    gripper = GripperClient(bus.session, name)
    ping = gripper.command(GripperCommand.TEST_PING)
    assert ping.success and str({"ur10": 1, "baxter": 4}[name]) in ping.message
    test = gripper.command(GripperCommand.TEST_GRASP)
    assert not test.success and not test.holding
    grasp = gripper.grasp()
    assert not grasp.success and not grasp.holding and grasp.message
    assert gripper.release().success


def test_grasp_the_block_then_release(fleet: tuple[Bus, str]) -> None:
    bus, name = fleet
    sim = SimClient(bus.session, name)
    sim.reset()
    gripper = GripperClient(bus.session, name)
    assert gripper.release().success
    block = sim.get_model_state("toy_block")
    at = place_at_block(bus.session, name, block, arm_joints(latest_joints(bus, name), name))
    grasp = gripper.grasp()
    assert grasp.success and grasp.holding, grasp.message
    assert gripper.holding()
    # lift it 0.1 m: it must come along (vacuum attachment or friction)
    above = arm_kinematics(name).ik(gripper_target(block, name, 0.1), np.asarray(at))
    move_joints(bus.session, name, at, [float(v) for v in above], 1.5)
    lifted = sim.get_model_state("toy_block")
    assert lifted.position.z == pytest.approx(block.position.z + 0.1, abs=0.01)
    assert gripper.holding()
    release = gripper.release()
    assert release.success and not release.holding
    assert not gripper.holding()


def test_unknown_codes_and_malformed_payloads(fleet: tuple[Bus, str]) -> None:
    bus, name = fleet
    raw = ServiceClient[Any](bus.session, f"grabber/{name}/gripper")
    with pytest.raises(ServiceError) as err:
        raw.call({"cmd_code": 42})
    assert err.value.code == "invalid_request" and "GRASP" in err.value.message
    with pytest.raises(ServiceError):
        raw.call({"cmd_code": "grasp"})
    with pytest.raises(ServiceError):
        raw.call({"cmd_code": 1, "test_upper_val": float("inf")})
    assert raw.call({"cmd_code": 0})["success"] is True


def test_passive_tool(module_bus: Bus, tmp_path: Path) -> None:
    """A fleet fitted with the passive tool (ID 6) says what it can and cannot tell."""
    fleet_file = tmp_path / "pusher.toml"
    text = (Path(__file__).parent.parent / "compose" / "ur10.toml").read_text()
    fleet_file.write_text(text.replace("gripper_id = 1 ", "gripper_id = 6 "))
    procs = [
        module_bus.service("services.params", "pusher", "--fleet-file", str(fleet_file)),
        module_bus.service(
            "services.executor",
            "pusher",
            "--fleet-file",
            str(fleet_file),
            "--rate",
            "max",
            timeout=60,
        ),
        module_bus.service("services.gripper", "pusher", "--fleet-file", str(fleet_file)),
    ]
    try:
        gripper = GripperClient(module_bus.session, "pusher")
        grasp = gripper.grasp()
        assert not grasp.success and "passive" in grasp.message
        release = gripper.release()
        assert release.success and not release.holding
        test = gripper.command(GripperCommand.TEST_GRASP)
        assert not test.holding and "no grasp sensor" in test.message
        out = run_cli(module_bus, "service", "call", "grabber/pusher/gripper", '{"cmd_code": 3}')
        assert out.returncode == 0 and '"holding": false' in out.stdout
    finally:
        for proc in reversed(procs):
            proc.stop()

"""Process level, both fleets: the coordinator moves the block by its ID.

The block's true pose is read from the simulator. BLIND_MANIP takes the pick-up pose as given;
PCL_VISION finds the block with the camera (object_finder), from poses nobody typed in.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import msgspec
import pytest
from conftest import ROOT, FleetHandle, shared_fleet

from objectgrabber.bus.action import ActionClient
from objectgrabber.bus.errors import GoalRejectedError
from objectgrabber.placement import placement_error
from objectgrabber.sdk import Coordinator, ManipFailed, SimClient, object_pose
from objectgrabber.sdk.gripper import GripperClient
from robots.catalogue import load_object_catalogue
from schemas.codes import GoalStatus, ManipFeedback, ManipReturn, ManipTask, PerceptionSource
from schemas.coordinator import CoordinatorFeedback, CoordinatorGoal, CoordinatorResult
from schemas.geometry import Pose

pytestmark = pytest.mark.slow

BLOCK = load_object_catalogue()[1000]
PICK = object_pose(0.5, -0.35, 0.7921, yaw=2.0011)
PLACE = object_pose(0.62, -0.15, 0.7925, yaw=math.pi / 2)


@pytest.fixture(scope="module", params=["ur10", "baxter"])
def fleet(request: pytest.FixtureRequest) -> FleetHandle:
    return shared_fleet(request.param)


@pytest.fixture
def fresh(fleet: FleetHandle) -> FleetHandle:
    """The fleet with its world reset (block at its first pose, arm at its waiting pose)."""
    SimClient(fleet.session, fleet.name).reset()
    return fleet


def true_error(fleet: FleetHandle, wanted: Pose) -> tuple[float, float, float]:
    """(horizontal [m], height [m], yaw [rad]) error of the block in the simulator."""
    block = SimClient(fleet.session, fleet.name).get_model_state("toy_block")
    return placement_error(block, wanted, BLOCK)


def client(fleet: FleetHandle) -> ActionClient[Any, CoordinatorResult]:
    return ActionClient(
        fleet.session,
        f"grabber/{fleet.name}/coordinator",
        CoordinatorResult,
        CoordinatorFeedback,
    )


def test_blind_manip_moves_the_block_from_the_pose_given(fresh: FleetHandle) -> None:
    seen: list[CoordinatorFeedback] = []
    cell = Coordinator(fresh.session, fresh.name, feedback=seen.append)
    result = cell.move(1000, PLACE, at=PICK)
    assert result.manip_return_code == ManipReturn.MANIP_SUCCESS, result.message
    assert result.object_grabber_return_code == 0
    dxy, dz, dyaw = true_error(fresh, PLACE.pose)
    assert dxy < 0.01 and abs(dz) < 0.004 and dyaw < math.radians(3), (dxy, dz, dyaw)
    assert not GripperClient(fresh.session, fresh.name).holding()
    statuses = {fb.feedback_status for fb in seen}
    assert {
        ManipFeedback.PICKUP_PLANNING_BUSY,
        ManipFeedback.PICKUP_MOTION_BUSY,
        ManipFeedback.PICKUP_SUCCESSFUL,
        ManipFeedback.DROPOFF_MOTION_BUSY,
    } <= statuses


def test_a_second_goal_is_refused_busy_and_a_cancel_leaves_a_cell_that_recovers(
    fresh: FleetHandle,
) -> None:
    actions = client(fresh)
    moving = threading.Event()

    def on_feedback(fb: CoordinatorFeedback) -> None:
        if fb.feedback_status == ManipFeedback.PICKUP_MOTION_BUSY:
            moving.set()

    goal = CoordinatorGoal(
        int(ManipTask.MANIP_OBJECT),
        1000,
        int(PerceptionSource.BLIND_MANIP),
        pickup_frame=PICK,
        dropoff_frame=PLACE,
    )
    running = actions.send_goal(goal, on_feedback)
    with pytest.raises(GoalRejectedError, match="busy"):
        actions.send_goal(goal)
    assert moving.wait(60), "no pick-up motion"
    running.cancel()
    outcome = running.result(timeout=60)
    assert outcome.status == GoalStatus.CANCELED
    assert outcome.result.manip_return_code == ManipReturn.ABORTED
    assert "cancel" in outcome.result.message
    # No reset: ordinary goals get the cell going again.
    cell = Coordinator(fresh.session, fresh.name)
    GripperClient(fresh.session, fresh.name).release()
    assert cell.move_to_pre_pose().manip_return_code == ManipReturn.MANIP_SUCCESS


def test_goals_it_cannot_do_end_aborted_with_a_reason(fresh: FleetHandle) -> None:
    cell = Coordinator(fresh.session, fresh.name)
    with pytest.raises(ManipFailed) as failure:
        cell.send(CoordinatorGoal(42))
    assert failure.value.code == ManipReturn.ABORTED and "unknown action_code 42" in str(
        failure.value
    )
    with pytest.raises(ManipFailed) as failure:
        cell.send(CoordinatorGoal(int(ManipTask.MANIP_OBJECT), 1000, 2, pickup_frame=PICK))
    assert failure.value.code == ManipReturn.FAILED_DROPOFF_PLAN
    block = SimClient(fresh.session, fresh.name).get_model_state("toy_block")
    assert block.position.z == pytest.approx(0.7925, abs=0.002)  # nothing moved it


def test_cli_task_pre_pose(fresh: FleetHandle) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "objectgrabber.cli.main", "task", fresh.name, "pre-pose", "--json"],
        env=fresh.env,
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert '"manip_return":"MANIP_SUCCESS"' in proc.stdout


# ---- with the camera (PCL_VISION) ------------------------------------------------------------


def run_example(fleet: FleetHandle, module: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", module, "--fleet", fleet.name, "--quiet", *args],
        env=fleet.env,
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )


def test_the_tester_moves_the_block_from_random_poses_nobody_typed_in(
    fresh: FleetHandle, tmp_path: Path
) -> None:
    log = tmp_path / "trials.jsonl"
    proc = run_example(
        fresh, "examples.coordinator_tester", "--trials", "3", "--seed", "7", "--log", str(log)
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    trials = [json.loads(line) for line in log.read_text().splitlines()]
    assert len(trials) == 3 and "summary:" in proc.stdout
    for trial in trials:
        assert trial["manip_return"] == "MANIP_SUCCESS", trial
        assert trial["true_error_mm"] < 10 and trial["true_yaw_error_deg"] < 3, trial
    # The last trial's drop-off is where the simulator has the block now.
    dxy, dz, dyaw = true_error(fresh, msgspec.convert(trials[-1]["dropoff"], Pose))
    assert dxy < 0.01 and abs(dz) < 0.004 and dyaw < math.radians(3)


def test_acquire_then_drop_off_examples(fresh: FleetHandle) -> None:
    sim = SimClient(fresh.session, fresh.name)
    start = object_pose(0.62, -0.12, 0.7925, yaw=0.7)
    sim.set_model_state("toy_block", start.pose)
    grabbed = run_example(fresh, "examples.acquire_block")
    assert grabbed.returncode == 0, grabbed.stdout + grabbed.stderr
    assert "the toy block is at (0.62" in grabbed.stdout
    assert GripperClient(fresh.session, fresh.name).holding()
    placed = run_example(fresh, "examples.dropoff_block", "--to", "0.52", "-0.3", "30")
    assert placed.returncode == 0, placed.stdout + placed.stderr
    dxy, dz, dyaw = true_error(fresh, object_pose(0.52, -0.3, 0.7925, yaw=math.radians(30)).pose)
    assert dxy < 0.01 and abs(dz) < 0.004 and dyaw < math.radians(3), (dxy, dz, dyaw)


def test_a_block_that_moved_before_the_grab_is_found_again_and_grabbed(
    fresh: FleetHandle,
) -> None:
    """The block is pushed elsewhere while the grab is being planned: the grab at the pose first
    seen fails, a new look finds it moved, and the second grab picks it up."""
    sim = SimClient(fresh.session, fresh.name)
    elsewhere = object_pose(0.64, -0.16, 0.7925, yaw=-0.4)
    pushed = threading.Event()

    def push(fb: CoordinatorFeedback) -> None:
        if fb.feedback_status == ManipFeedback.PICKUP_MOTION_BUSY and not pushed.is_set():
            pushed.set()
            sim.set_model_state("toy_block", elsewhere.pose)

    cell = Coordinator(fresh.session, fresh.name, feedback=push)
    result = cell.send(CoordinatorGoal(int(ManipTask.GRAB_OBJECT), 1000))
    assert pushed.is_set()
    assert result.manip_return_code == ManipReturn.MANIP_SUCCESS, result.message
    assert result.object_pose is not None
    seen = result.object_pose.pose.position
    assert math.hypot(seen.x - 0.64, seen.y + 0.16) < 0.005  # the second look
    assert GripperClient(fresh.session, fresh.name).holding()
    cell.drop_off(1000, PLACE)  # leave the cell as it was asked to be
    dxy, _, _ = true_error(fresh, PLACE.pose)
    assert dxy < 0.01


def test_an_object_it_does_not_know_is_failed_perception(fresh: FleetHandle) -> None:
    with pytest.raises(ManipFailed) as failure:
        Coordinator(fresh.session, fresh.name).find(4242)
    assert failure.value.code == ManipReturn.FAILED_PERCEPTION
    assert failure.value.result.object_finder_return_code == 2


def test_stack_one_block_on_another_found_on_the_table(fresh: FleetHandle) -> None:
    sim = SimClient(fresh.session, fresh.name)
    try:
        proc = run_example(fresh, "examples.stack_blocks")
        assert proc.returncode == 0, proc.stdout + proc.stderr
        poses = sim.get_model_states(["toy_block", "toy_block_2"])
        low, high = sorted(poses.values(), key=lambda p: p.position.z)
        dxy, dz, dyaw = placement_error(high, low, BLOCK)
        assert dxy < 0.01 and dyaw < math.radians(3), (dxy, dyaw)
        assert abs(dz - 2 * BLOCK.top) < 0.004, dz  # resting on the other block
    finally:
        sim.delete_model("toy_block_2")

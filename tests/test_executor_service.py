"""Process level: the executor service on both robots (world, trajectories, hardware, sim/*)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest
from conftest import Bus, joint_states, joints_after, latest_joints, run_cli, wait_until

from objectgrabber.bus.action import ActionClient
from objectgrabber.bus.errors import GoalRejectedError, ServiceError
from objectgrabber.bus.subscriber import LatestSubscriber
from objectgrabber.sdk.sim import HardwareClient, SimClient
from robots.spec import load_robot
from schemas.codes import GoalStatus, TrajectoryError
from schemas.geometry import Point, Pose, Quaternion
from schemas.sim import SpawnModel
from schemas.trajectory import (
    FollowJointTrajectoryFeedback,
    FollowJointTrajectoryResult,
    JointState,
)

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", params=["ur10", "baxter"])
def fleet(request: pytest.FixtureRequest, module_bus: Bus) -> Iterator[tuple[Bus, str]]:
    proc = module_bus.service("services.executor", request.param, "--rate", "max", timeout=60)
    yield module_bus, request.param
    proc.stop()


def smoothstep(s: float) -> float:
    """3s² − 2s³: 0 → 1 with zero slope at both ends."""
    return s * s * (3 - 2 * s)


def trajectory(fleet: str, start: list[float], delta: float, duration: float) -> dict[str, Any]:
    spec = load_robot(fleet)
    goal = [q + delta for q in start]
    n = 20
    points = [
        {
            "positions": [
                a + (b - a) * (i / n) ** 2 * (3 - 2 * i / n)
                for a, b in zip(start, goal, strict=True)
            ],
            "time_from_start": duration * i / n,
        }
        for i in range(n + 1)
    ]
    return {"trajectory": {"joint_names": spec.arm.joints, "points": points}}


def client(bus: Bus, fleet: str) -> ActionClient[Any, FollowJointTrajectoryResult]:
    return ActionClient(
        bus.session,
        f"grabber/{fleet}/follow_joint_trajectory",
        FollowJointTrajectoryResult,
        FollowJointTrajectoryFeedback,
    )


def test_world_at_start(fleet: tuple[Bus, str]) -> None:
    bus, name = fleet
    sim = SimClient(bus.session, name)
    sim.reset()
    assert set(sim.list_models()) >= {name, "table", "toy_block"}
    block = sim.get_model_state("toy_block")
    assert block.position.z == pytest.approx(0.7925, abs=0.001)
    assert (block.position.x, block.position.y) == pytest.approx((0.5, -0.35), abs=0.002)
    js = latest_joints(bus, name)
    waiting = load_robot(name).arm.waiting_pose
    assert js.position[: len(waiting)] == pytest.approx(waiting, abs=0.01)


def test_trajectory_executes_and_final_joints_match(fleet: tuple[Bus, str]) -> None:
    bus, name = fleet
    SimClient(bus.session, name).reset()
    start = latest_joints(bus, name).position[: len(load_robot(name).arm.joints)]
    feedback: list[FollowJointTrajectoryFeedback] = []
    outcome = client(bus, name).run(trajectory(name, start, -0.2, 1.0), feedback.append, 60)
    assert outcome.status == GoalStatus.SUCCEEDED, outcome.result
    assert outcome.result.error_code == TrajectoryError.SUCCESSFUL
    assert feedback and feedback[-1].progress == pytest.approx(1.0)
    joints = joint_states(bus.session, name)
    try:
        end = joints_after(joints, 0.2).position[: len(start)]  # settled
    finally:
        joints.close()
    assert end == pytest.approx([q - 0.2 for q in start], abs=0.01)


def test_a_result_names_the_state_at_the_trajectorys_end(fleet: tuple[Bus, str]) -> None:
    """A result's ``stamp`` names the joint state at the end, published before the result:
    whoever reads the arm after a result (cart_move's result and tool pose, a client's next
    plan) waits for a state that new and finds the arm where the trajectory left it. At
    ``--rate max`` the periodic publication (at most 250 a second) lags many physics steps
    behind the simulation: the newest state as a result arrives may be from before the end."""
    bus, name = fleet
    SimClient(bus.session, name).reset()
    n = len(load_robot(name).arm.joints)
    start = latest_joints(bus, name).position[:n]
    latest = LatestSubscriber(bus.session, f"grabber/{name}/joint_states", JointState)
    try:
        for delta in (-0.3, 0.3) * 3:
            goal = trajectory(name, start, delta, 0.5)
            final = goal["trajectory"]["points"][-1]["positions"]
            outcome = client(bus, name).run(goal, None, 60)
            assert outcome.status == GoalStatus.SUCCEEDED, outcome.result
            stamp = outcome.result.stamp
            assert stamp >= 0.5  # (the world was reset: the trajectory alone took 0.5 s)
            state = latest.take()
            deadline = time.monotonic() + 5.0
            while (state is None or state.stamp < stamp) and time.monotonic() < deadline:
                time.sleep(0.002)
                state = latest.take()
            assert state is not None and state.stamp >= stamp
            assert state.position[:n] == pytest.approx(final, abs=0.01)  # the goal tolerance
            start = final
    finally:
        latest.close()


def test_cancel_stops_the_arm(fleet: tuple[Bus, str]) -> None:
    bus, name = fleet
    SimClient(bus.session, name).reset()
    start = latest_joints(bus, name).position[: len(load_robot(name).arm.joints)]
    c = client(bus, name)
    joints = joint_states(bus.session, name)
    try:
        goal = c.send_goal(trajectory(name, start, -0.6, 20.0))
        joints_after(joints, 0.3)  # moving
        goal.cancel()
        outcome = goal.result(timeout=30)
        assert outcome.status == GoalStatus.CANCELED
        first = joints.wait(5.0)
        second = joints_after(joints, 0.3)
    finally:
        joints.close()
    assert max(abs(v) for v in second.velocity[: len(start)]) < 0.01
    assert second.position[: len(start)] == pytest.approx(first.position[: len(start)], abs=2e-3)


@pytest.mark.parametrize(
    ("mutate", "code", "text"),
    [
        (
            lambda g: g["trajectory"]["joint_names"].__setitem__(0, "elbow_of_nobody"),
            -2,
            "elbow_of_nobody",
        ),
        (lambda g: g["trajectory"]["points"][3].__setitem__("time_from_start", 0.0), -1, "point"),
        (lambda g: g["trajectory"]["points"][-1]["positions"].__setitem__(1, 40.0), -1, "limit"),
        (
            lambda g: [
                p["positions"].__setitem__(0, p["positions"][0] + 1.0)
                for p in g["trajectory"]["points"]
            ],
            -1,
            "current",
        ),
        (
            lambda g: [
                p.__setitem__("time_from_start", p["time_from_start"] * 1e-3)
                for p in g["trajectory"]["points"]
            ],
            -1,
            "beyond its limit",
        ),
    ],
    ids=["unknown_joint", "decreasing_time", "beyond_limits", "jump_from_current", "too_fast"],
)
def test_bad_trajectories_are_rejected(
    fleet: tuple[Bus, str], mutate: Any, code: int, text: str
) -> None:
    bus, name = fleet
    start = latest_joints(bus, name).position[: len(load_robot(name).arm.joints)]
    goal = trajectory(name, start, -0.05, 0.5)
    mutate(goal)
    outcome = client(bus, name).run(goal, timeout=30)
    assert outcome.status == GoalStatus.ABORTED
    assert outcome.result.error_code == code
    assert text in outcome.result.message.lower(), outcome.result.message


def test_nan_in_a_trajectory_is_invalid(fleet: tuple[Bus, str]) -> None:
    bus, name = fleet
    start = latest_joints(bus, name).position[: len(load_robot(name).arm.joints)]
    goal = trajectory(name, start, -0.05, 0.5)
    goal["trajectory"]["points"][2]["positions"][0] = float("nan")
    with pytest.raises(ServiceError) as err:
        client(bus, name).send_goal(goal)
    assert err.value.code == "invalid_request"


def test_second_trajectory_is_busy(fleet: tuple[Bus, str]) -> None:
    bus, name = fleet
    SimClient(bus.session, name).reset()
    start = latest_joints(bus, name).position[: len(load_robot(name).arm.joints)]
    c = client(bus, name)
    goal = c.send_goal(trajectory(name, start, -0.1, 3.0))
    with pytest.raises(GoalRejectedError, match="busy"):
        c.send_goal(trajectory(name, start, -0.1, 3.0))
    goal.cancel()
    goal.result(timeout=30)


def test_models_reset_and_errors(fleet: tuple[Bus, str]) -> None:
    bus, name = fleet
    sim = SimClient(bus.session, name)
    moved = Pose(Point(0.6, -0.2, 0.80), Quaternion())
    sim.set_model_state("toy_block", moved)
    assert sim.get_model_state("toy_block").position.x == pytest.approx(0.6, abs=0.002)
    with pytest.raises(ServiceError) as err:
        sim.get_model_state("nothing")
    assert err.value.code == "unknown_model" and "toy_block" in err.value.message
    sim.spawn_model(
        SpawnModel(
            "can", "cylinder", [0.066, 0.122], 0.39, Pose(Point(0.7, 0.2, 0.84), Quaternion())
        )
    )
    assert "can" in sim.list_models()
    sim.delete_model("can")
    assert "can" not in sim.list_models()
    several = sim.get_model_states(["toy_block", "nothing", "table"])
    assert list(several) == ["toy_block", "table"]  # asked at once; an unknown model left out
    assert several["toy_block"].position.x == pytest.approx(0.6, abs=0.002)
    sim.reset()
    assert sim.get_model_state("toy_block").position.x == pytest.approx(0.5, abs=0.002)
    png = sim.snapshot()
    assert png.startswith(b"\x89PNG")


def test_hardware_state_and_wrong_hardware(fleet: tuple[Bus, str]) -> None:
    bus, name = fleet
    hw = HardwareClient(bus.session, name)
    state = hw.state()
    if name == "ur10":
        assert state.vacuum is not None and state.fingers is None
        assert hw.vacuum(True).holding == ""  # nothing at the cup in the waiting pose
        assert hw.vacuum(False).enabled is False
        with pytest.raises(ServiceError):
            hw.fingers(0.01, 10.0)
    else:
        assert state.fingers is not None and state.vacuum is None
        hw.fingers(0.0065, 20.0)
        assert wait_until(lambda: not hw.state().fingers.moving, 10)  # type: ignore[union-attr]
        fingers = hw.state().fingers
        assert fingers is not None and not fingers.stalled  # closed on nothing
        with pytest.raises(ServiceError):
            hw.vacuum(True)
        hw.fingers(0.048, 20.0)


def test_cli_snapshot(fleet: tuple[Bus, str], tmp_path: Any) -> None:
    bus, name = fleet
    out = run_cli(
        bus,
        "sim",
        "snapshot",
        name,
        "-o",
        str(tmp_path / "s.png"),
        "--width",
        "160",
        "--height",
        "120",
    )
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "s.png").read_bytes().startswith(b"\x89PNG")
    out = run_cli(
        bus, "service", "call", f"grabber/{name}/sim/get_model_state", '{"model_name": "toy_block"}'
    )
    assert out.returncode == 0 and '"position"' in out.stdout

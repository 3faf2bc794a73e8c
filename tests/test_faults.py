"""Faults at process level: services killed mid-grab, the router restarted, a service frozen,
the supervisor killed. Every wait is bounded; one UR10 fleet (``--rate max``) serves the module,
whose last test kills its supervisor.

* A service killed with ``kill -9`` while a grab runs: the grab completes correctly, or ends
  ABORTED with a clear code within 2 s (never a hang, never a false success); the supervisor
  restarts it, the fleet is ready again and the next grab succeeds. A restarted executor's world
  is fresh (block on the table, arm at the waiting pose, vacuum off) and everyone reports that.
* The object_grabber killed mid-goal: ``get_result`` fails within 1 s (``ServerGoneError``); the
  new one asks the gripper what it holds before it serves goals.
* The router killed: the supervisor starts a new one, every service reconnects (same PIDs).
* A frozen service (SIGSTOP) turns ``stale`` within the lease and ``ready`` again on SIGCONT.
* The supervisor killed with ``kill -9``: nothing it started outlives it; the port is free.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import pytest
from conftest import joint_states
from reliability_helpers import (
    BLOCK_START,
    PICK,
    PLACE,
    wait_all_ready,
    wait_for,
    wait_restarted,
)

from compose.fleet import load_fleet
from compose.testing import Fleet
from objectgrabber.bus.action import ActionClient, GoalOutcome
from objectgrabber.bus.errors import BusError, GoalRejectedError, ServerGoneError
from objectgrabber.bus.session import open_client
from objectgrabber.bus.subscriber import Subscriber
from objectgrabber.sdk import ObjectGrabber, SimClient, TaskFailed
from objectgrabber.sdk.gripper import GripperClient
from objectgrabber.sdk.sim import HardwareClient
from robots.spec import load_robot
from schemas import keys
from schemas.cart_move import CartMoveResult
from schemas.codes import ActionCode, CartCommand, GoalStatus, GrabberReturn
from schemas.geometry import Header, PoseStamped
from schemas.object_grabber import ObjectGrabberFeedback, ObjectGrabberGoal, ObjectGrabberResult
from schemas.trajectory import Clock, JointState

pytestmark = pytest.mark.slow

#: A killed service's grab must end within this [s, wall clock] (the issue's bound).
DETECT_BOUND = 2.0
#: A killed object_grabber's client must hear of it within this [s].
SERVER_GONE_BOUND = 1.0
#: Longest wait for a service to be restarted and ready [s] (cart_move loads for seconds;
#: the test machines are shared and loaded).
RESTART_BOUND = 60.0
#: Slow grabs (speed factor) so that a kill lands mid-motion even at --rate max.
SLOW = 0.1
#: The slowest grab: still moving when a frozen service's lease (3 s) expires.
SLOWEST = 0.01

#: Measurements, printed at the end: what -> seconds.
TIMES: dict[str, float] = {}


@dataclass
class Cell:
    """The module's fleet and a client session to it."""

    fleet: Fleet
    session: Any = field(init=False)

    def __post_init__(self) -> None:
        self.session = open_client([self.fleet.endpoint])

    @property
    def name(self) -> str:
        return self.fleet.name

    def grabber_client(self) -> ActionClient[ObjectGrabberGoal, ObjectGrabberResult]:
        return ActionClient(
            self.session,
            f"grabber/{self.name}/object_grabber",
            ObjectGrabberResult,
            ObjectGrabberFeedback,
        )

    def reset(self) -> None:
        SimClient(self.session, self.name).reset()

    def block_z(self) -> float:
        return SimClient(self.session, self.name).get_model_state("toy_block").position.z


@pytest.fixture(scope="module")
def cell(request: pytest.FixtureRequest) -> Iterator[Cell]:
    fleet = Fleet(
        "ur10", name=f"faults{os.getpid()}", overrides={"executor.rate": "max"}, ready_timeout=120
    )
    fleet.start()
    c = Cell(fleet)
    failures = request.session.testsfailed
    try:
        yield c
    finally:
        lines = ["faults: seconds (wall clock)"] + [
            f"  {what:48s} {secs:7.3f}" for what, secs in TIMES.items()
        ]
        capture = request.config.pluginmanager.getplugin("capturemanager")
        with capture.global_and_fixture_disabled():
            print("\n" + "\n".join(lines))
        c.session.close()
        fleet.stop()
        if request.session.testsfailed == failures:
            shutil.rmtree(fleet.run_root, ignore_errors=True)


def grab_ok(cell: Cell) -> None:
    """Out of whatever a fault left, with ordinary goals only (no ``sim/reset``, no
    ``set_model_state``): the waiting pose, a grab where the block lies (read, not set) and a
    drop-off at the pick-up pose all succeed, and the block really is lifted and put down."""
    grabber = ObjectGrabber(cell.session, cell.name, timeout=60)
    gripper = GripperClient(cell.session, cell.name)
    assert grabber.move_to_waiting_pose().return_code == 0
    if gripper.holding():  # a fault left the block in the gripper: put it down first
        assert grabber.dropoff(1000, PICK).return_code == 0
    lying = SimClient(cell.session, cell.name).get_model_state("toy_block")
    result = grabber.grab(1000, PoseStamped(lying, Header("world")))
    assert result.return_code == 0, result
    assert cell.block_z() > lying.position.z + 0.08, "reported a grab, but the block is not lifted"
    assert gripper.holding()
    assert grabber.dropoff(1000, PICK).return_code == 0
    assert not gripper.holding()
    block = SimClient(cell.session, cell.name).get_model_state("toy_block").position
    assert (block.x, block.y, block.z) == pytest.approx(BLOCK_START, abs=0.005)


class JointWatch:
    """Records the arm's joint_states (wall-clock arrival, positions) while open."""

    def __init__(self, cell: Cell) -> None:
        self.samples: list[tuple[float, list[float]]] = []
        self._lock = threading.Lock()
        self._sub = joint_states(cell.session, cell.name, self._on_message)
        wait_for(lambda: bool(self.samples), 10, "joint_states")

    def _on_message(self, msg: JointState) -> None:
        with self._lock:
            self.samples.append((time.monotonic(), list(msg.position)))

    def since(self, t: float) -> list[list[float]]:
        """Positions received after monotonic time ``t``."""
        with self._lock:
            return [q for at, q in self.samples if at > t]

    def spread(self, t: float) -> float:
        """The largest change of any joint after ``t`` [rad] (0 if nothing arrived)."""
        qs = self.since(t)
        if not qs:
            return 0.0
        return max(max(col) - min(col) for col in zip(*qs, strict=True))

    def close(self) -> None:
        self._sub.close()


def read_clock(cell: Cell, timeout: float = 5.0) -> float:
    """The executor's simulated time now [s] (one ``clock`` message)."""
    sub = Subscriber(cell.session, keys.service_key(cell.name, keys.CLOCK), Clock)
    try:
        return sub.wait(timeout).time
    finally:
        sub.close()


@dataclass
class Kill:
    """A grab interrupted by killing one service."""

    outcome: GoalOutcome[ObjectGrabberResult]
    detect: float  # kill to the grab's end [s]
    restart: float  # kill to the service ready again [s]


def kill_mid_grab(cell: Cell, service: str, stage: str, min_progress: float = 0.0) -> Kill:
    """Start a slow grab, kill ``service`` once the grab reports ``stage``, wait for the end of
    the grab (bounded) and for the service's restart."""
    cell.reset()  # the fault's starting point, not a repair
    reached = threading.Event()

    def on_feedback(fb: ObjectGrabberFeedback) -> None:
        if fb.stage == stage and fb.progress >= min_progress:
            reached.set()

    goal = cell.grabber_client().send_goal(
        ObjectGrabberGoal(ActionCode.GRAB_OBJECT, 1000, PICK, speed_factor=SLOW),
        on_feedback,
    )
    assert reached.wait(60), f"the grab never reached {stage}"
    pid = cell.fleet.pids()[service]
    restarted: list[float] = []
    watcher = threading.Thread(
        target=lambda: restarted.append(wait_restarted(cell.fleet, service, pid, RESTART_BOUND))
    )
    os.kill(pid, signal.SIGKILL)
    watcher.start()
    killed = time.monotonic()
    outcome = goal.result(timeout=60)  # bounded: a hang fails here
    detect = time.monotonic() - killed
    watcher.join(RESTART_BOUND + 5)
    assert restarted, f"{service} was not restarted (states {cell.fleet.states()})"
    wait_all_ready(cell.fleet, RESTART_BOUND)
    assert "killed by SIGKILL" in cell.fleet.log(service)
    return Kill(outcome, detect, restarted[0])


def judge(cell: Cell, service: str, run: Kill, must_fail: bool) -> None:
    """A correct completion or a clear failure in time; record the numbers."""
    result = run.outcome.result
    if run.outcome.status == GoalStatus.SUCCEEDED:
        assert not must_fail, f"false success after killing {service}: {result}"
        assert result.return_code == 0
        assert GripperClient(cell.session, cell.name).holding(), "success, but nothing held"
        assert cell.block_z() > BLOCK_START[2] + 0.08, "success, but the block is on the table"
        TIMES[f"{service}: grab completed after the kill"] = run.detect
    else:
        assert run.outcome.status == GoalStatus.ABORTED, run.outcome
        assert result.return_code != 0 and result.message, result
        code = GrabberReturn(result.return_code)  # a known code of the grabber's own
        assert run.detect < DETECT_BOUND, f"{service}: failure after {run.detect:.2f} s: {result}"
        TIMES[f"{service}: grab failed ({code.name})"] = run.detect
    TIMES[f"{service}: kill to ready again"] = run.restart


# ---------------------------------------------------------------- killed lower layers


@pytest.mark.parametrize(
    ("service", "stage", "must_fail"),
    [
        ("manip_query", "plan", False),  # asked while planning only
        ("gripper", "descend", False),  # GRASP comes next: dead or restarted by then
        ("cart_move", "approach", True),  # mid-motion: the grabber loses its arm
        ("params", "approach", False),  # read at start-up only
        ("frames", "plan", False),  # cart_move caches static frames
    ],
)
def test_kill_a_lower_layer_mid_grab(cell: Cell, service: str, stage: str, must_fail: bool) -> None:
    run = kill_mid_grab(cell, service, stage, 0.2 if stage == "approach" else 0.0)
    judge(cell, service, run, must_fail)
    grab_ok(cell)


def test_kill_the_executor_while_holding_the_block(cell: Cell) -> None:
    """The world restarts fresh: the grab fails, and every layer reports the new truth."""
    before = read_clock(cell)
    run = kill_mid_grab(cell, "executor", "depart", 0.8)
    judge(cell, "executor", run, must_fail=True)
    assert run.outcome.result.return_code == GrabberReturn.FAILED_CANNOT_REACH_DEPART_POSE
    # the truth after a restart: block back on the table, arm waiting, vacuum off
    block = SimClient(cell.session, cell.name).get_model_state("toy_block").position
    assert (block.x, block.y, block.z) == pytest.approx(BLOCK_START, abs=0.003)
    assert not GripperClient(cell.session, cell.name).holding()
    vacuum = HardwareClient(cell.session, cell.name).state().vacuum
    assert vacuum is not None and not vacuum.enabled and not vacuum.holding
    arm: ActionClient[Any, CartMoveResult] = ActionClient(
        cell.session, f"grabber/{cell.name}/cart_move", CartMoveResult
    )
    q = arm.run({"command_code": CartCommand.GET_TOOL_POSE}, timeout=30).result
    assert q.q_arm == pytest.approx(load_robot("ur10").arm.waiting_pose, abs=0.01)
    # cart_move follows the new executor's clock (it used to keep the old, larger time)
    now = read_clock(cell)
    assert before > 5.0 and now < before
    assert q.current_pose_gripper is not None
    assert abs(q.current_pose_gripper.header.stamp - now) < 1.0, (q, now)
    grab_ok(cell)


# ---------------------------------------------------------------- the object grabber


def test_object_grabber_killed_mid_goal(cell: Cell) -> None:
    """The client hears ServerGoneError within 1 s; the new grabber checks the gripper first."""
    cell.reset()  # the fault's starting point, not a repair
    moving = threading.Event()
    goal = cell.grabber_client().send_goal(
        ObjectGrabberGoal(ActionCode.GRAB_OBJECT, 1000, PICK, speed_factor=SLOW),
        lambda fb: moving.set() if fb.stage == "approach" else None,
    )
    assert moving.wait(60)
    waiting = threading.Event()
    failure: list[BaseException] = []

    def wait_result() -> None:
        waiting.set()
        try:
            goal.result(timeout=30)
        except BaseException as exc:
            failure.append(exc)

    waiter = threading.Thread(target=wait_result)
    waiter.start()
    assert waiting.wait(5)
    time.sleep(0.05)  # the waiter is now inside get_result
    pid = cell.fleet.pids()["object_grabber"]
    os.kill(pid, signal.SIGKILL)
    killed = time.monotonic()
    waiter.join(10)
    gone = time.monotonic() - killed
    assert failure and isinstance(failure[0], ServerGoneError), failure
    assert gone < SERVER_GONE_BOUND, gone
    TIMES["object_grabber: get_result fails (ServerGoneError)"] = gone
    wait_restarted(cell.fleet, "object_grabber", pid, RESTART_BOUND)
    TIMES["object_grabber: kill to ready again"] = time.monotonic() - killed
    assert_checked_gripper_before_serving(cell, pid, "empty")
    grab_ok(cell)


def test_object_grabber_restarted_while_holding(cell: Cell) -> None:
    """Killed after the grasp: the new grabber knows the block is held and drops it off."""
    cell.reset()  # the fault's starting point, not a repair
    departing = threading.Event()
    goal = cell.grabber_client().send_goal(
        ObjectGrabberGoal(ActionCode.GRAB_OBJECT, 1000, PICK, speed_factor=SLOW),
        lambda fb: departing.set() if fb.stage == "depart" else None,
    )
    assert departing.wait(60)
    pid = cell.fleet.pids()["object_grabber"]
    os.kill(pid, signal.SIGKILL)
    with pytest.raises(ServerGoneError):
        goal.result(timeout=30)
    wait_restarted(cell.fleet, "object_grabber", pid, RESTART_BOUND)
    assert_checked_gripper_before_serving(cell, pid, "holding an object")
    grabber = ObjectGrabber(cell.session, cell.name, timeout=60)
    with pytest.raises(TaskFailed) as refused:  # it knows: no second grab while holding
        grabber.grab(1000, PICK)
    assert refused.value.name == "GRIPPER_FAILURE" and "already holds" in refused.value.message
    assert grabber.dropoff(1000, PLACE).return_code == 0
    block = SimClient(cell.session, cell.name).get_model_state("toy_block").position
    assert (block.x, block.y) == pytest.approx(PLACE.pose.position.as_list()[:2], abs=0.01)
    assert not GripperClient(cell.session, cell.name).holding()
    cell.reset()  # the fault's starting point, not a repair


def assert_checked_gripper_before_serving(cell: Cell, old_pid: int, held: str) -> None:
    """In the new process's log, the TEST_GRASP answer comes before the goals are served
    (the action server is declared after it, the liveliness token last)."""
    log = cell.fleet.log("object_grabber")
    new = log[log.rindex(f"--- pid {old_pid} killed by SIGKILL") :]
    checked = new.index(f"gripper 1 is {held}")
    assert checked < new.index("object_grabber ready on fleet"), new


# ---------------------------------------------------------------- router, freeze


def test_router_restart_mid_grab(cell: Cell) -> None:
    """The router killed while a grab moves the arm: the grab fails at once (every layer lost
    the one below; no hang, no false success), the supervisor starts a new router, every
    service reconnects in its own process, and the next grab succeeds."""
    pids = cell.fleet.pids()
    router = cell.fleet.router_pid
    assert router is not None
    cell.reset()  # the fault's starting point, not a repair
    moving = threading.Event()
    goal = cell.grabber_client().send_goal(
        ObjectGrabberGoal(ActionCode.GRAB_OBJECT, 1000, PICK, speed_factor=SLOW),
        lambda fb: moving.set() if fb.stage == "approach" else None,
    )
    assert moving.wait(60)
    os.kill(router, signal.SIGKILL)
    killed = time.monotonic()
    with pytest.raises(ServerGoneError):  # the client cannot tell a lost router from a dead server
        goal.result(timeout=30)
    TIMES["router: a waiting client hears ServerGoneError"] = time.monotonic() - killed
    wait_for(lambda: cell.fleet.router_pid not in (None, router), 30, "a new router")
    TIMES["router: kill to new router"] = time.monotonic() - killed
    # every service reconnects by itself (stale -> ready), none is restarted
    wait_for(lambda: "stale" not in cell.fleet.states().values(), 30, "services reconnected")
    wait_all_ready(cell.fleet, 30)
    assert cell.fleet.pids() == pids
    wait_for(lambda: _test_code_ok(cell), 30, "object_grabber answers again")
    TIMES["router: kill to fleet usable"] = time.monotonic() - killed
    assert "our router" in cell.fleet.log("supervisor")
    # the grab did not go on behind the client's back: nothing held, the block on the table
    wait_for(lambda: not _grabbing(cell), 30, "the interrupted grab has ended")
    assert not GripperClient(cell.session, cell.name).holding()
    assert cell.block_z() == pytest.approx(BLOCK_START[2], abs=0.003)
    grab_ok(cell)


def _grabbing(cell: Cell) -> bool:
    """Whether the object_grabber is still busy with a goal."""
    try:
        cell.grabber_client().run(ObjectGrabberGoal(ActionCode.TEST_CODE), timeout=10)
    except GoalRejectedError:
        return True
    return False


def _test_code_ok(cell: Cell) -> bool:
    try:
        return ObjectGrabber(cell.session, cell.name, timeout=5).test().return_code == 0
    except BusError:
        return False


def test_frozen_service_turns_stale(cell: Cell) -> None:
    """SIGSTOP: stale within the lease (3 s), logged, shown by ``grabber list``; a grab fails
    clearly meanwhile; SIGCONT: ready again in the same process."""
    pid = cell.fleet.pids()["manip_query"]
    os.kill(pid, signal.SIGSTOP)
    try:
        stale = cell.fleet.wait_state("manip_query", "stale", timeout=15)
        TIMES["manip_query frozen: stale after (lease 3 s)"] = stale
        assert stale < 3.0 + 2.0
        assert "manip_query: ready -> stale" in cell.fleet.log("supervisor")
        listing = subprocess.run(
            [sys.executable, "-m", "objectgrabber.cli.main", "list", cell.name],
            env={**os.environ, "GRABBER_ZENOH_CONNECT": cell.fleet.endpoint},
            capture_output=True,
            text=True,
            timeout=30,
        )
        line = next(ln for ln in listing.stdout.splitlines() if "manip_query" in ln)
        assert "stale" in line, listing.stdout
        cell.reset()  # the fault's starting point, not a repair
        start = time.monotonic()
        with pytest.raises(TaskFailed) as failed:
            ObjectGrabber(cell.session, cell.name, timeout=30).grab(1000, PICK)
        assert failed.value.name == "LOWER_LAYER_UNAVAILABLE", failed.value
        assert time.monotonic() - start < DETECT_BOUND
    finally:
        os.kill(pid, signal.SIGCONT)
    TIMES["manip_query resumed: ready after"] = cell.fleet.wait_state("manip_query", "ready", 15)
    assert cell.fleet.pids()["manip_query"] == pid
    grab_ok(cell)


# ---------------------------------------------------------------- recovery without a reset
# Each case leaves the cell as the fault left it and gets out with ordinary goals (grab_ok).

#: How long the frozen cart_move stays frozen: longer than the lease (3 s) [s, wall clock].
FREEZE = 5.0
#: How far the arm may still move after a goal ended ABORTED: the executor's stop ramp [rad].
STOP_RAMP = 0.02
#: After this long past ABORTED [s, wall clock] the arm is at rest: nothing may move.
AT_REST = 1.0


def _sim_time_passes(cell: Cell, seconds: float) -> None:
    """Wait (bounded) until ``seconds`` of simulated time have passed."""
    start = read_clock(cell)
    wait_for(lambda: read_clock(cell) > start + seconds, 60, f"{seconds} s of simulated time")


def test_frozen_cart_move_moves_nothing_after_the_grab_aborts(cell: Cell) -> None:
    """SIGSTOP of cart_move for 5 s during the approach: the grab ends ABORTED (19) at the
    lease; the executor stops the trajectory whose client is gone; on SIGCONT nothing runs
    (no joint moves after ABORTED), and the next goals succeed."""
    cell.reset()  # the fault's starting point, not a repair
    moving = threading.Event()
    goal = cell.grabber_client().send_goal(
        ObjectGrabberGoal(int(ActionCode.GRAB_OBJECT), 1000, PICK, speed_factor=SLOWEST),
        lambda fb: moving.set() if fb.stage == "approach" and fb.progress > 0.12 else None,
    )
    assert moving.wait(60)
    watch = JointWatch(cell)
    pid = cell.fleet.pids()["cart_move"]
    os.kill(pid, signal.SIGSTOP)
    frozen = time.monotonic()
    try:
        outcome = goal.result(timeout=30)
        ended = time.monotonic()
        assert outcome.status == GoalStatus.ABORTED, outcome
        assert outcome.result.return_code == GrabberReturn.LOWER_LAYER_UNAVAILABLE, outcome
        TIMES["cart_move frozen: grab ABORTED after"] = ended - frozen
        wait_for(lambda: time.monotonic() > frozen + FREEZE, FREEZE + 1, "the freeze")
    finally:
        os.kill(pid, signal.SIGCONT)
    try:
        cell.fleet.wait_state("cart_move", "ready", 30)
        _sim_time_passes(cell, 30.0)  # longer than the rest of the approach would take
        assert watch.spread(ended) < STOP_RAMP, watch.spread(ended)
        assert watch.spread(ended + AT_REST) < 1e-4, "a joint moved after the goal ABORTED"
    finally:
        watch.close()
    assert "is gone: cancelling" in cell.fleet.log("executor")
    grab_ok(cell)


def test_a_motion_request_queued_in_a_frozen_cart_move_never_runs(cell: Cell) -> None:
    """The ghost motion: an EXECUTE sent to a frozen cart_move queues there; its client gives
    up (no acceptance within 2 s); on SIGCONT cart_move refuses it (its deadline passed) and
    the arm stays where it is."""
    grab_ok(cell)
    arm: ActionClient[Any, CartMoveResult] = ActionClient(
        cell.session, f"grabber/{cell.name}/cart_move", CartMoveResult
    )
    plan = arm.run(
        {"command_code": int(CartCommand.PLAN_PATH_CURRENT_TO_WAITING_POSE)}, timeout=30
    ).result
    assert plan.return_code == 0, plan
    watch = JointWatch(cell)
    pid = cell.fleet.pids()["cart_move"]
    os.kill(pid, signal.SIGSTOP)
    sent = time.monotonic()
    try:
        with pytest.raises(BusError):  # NoServiceError: no acceptance in time
            arm.send_goal(
                {"command_code": int(CartCommand.EXECUTE_PLANNED_PATH), "plan_id": plan.plan_id},
                timeout=2.0,
            )
        wait_for(lambda: time.monotonic() > sent + FREEZE, FREEZE + 1, "the freeze")
    finally:
        os.kill(pid, signal.SIGCONT)
    try:
        cell.fleet.wait_state("cart_move", "ready", 30)
        wait_for(lambda: "late: refused" in cell.fleet.log("cart_move"), 30, "the refusal")
        _sim_time_passes(cell, plan.computed_arrival_time + 2.0)
        assert watch.spread(sent) < 1e-4, "the queued motion ran"
    finally:
        watch.close()
    grab_ok(cell)


def test_gripper_lost_at_grasp_while_the_vacuum_holds(cell: Cell) -> None:
    """The gripper freezes at GRASP after switching the vacuum on (the test switches it on
    through ``hw/vacuum``, as the gripper's last act): the grab fails GRIPPER_FAILURE, the arm
    backs off holding the block (off the table) and the result says what to do; the next goals
    succeed once the gripper is back."""
    cell.reset()  # the fault's starting point, not a repair
    stages: list[str] = []
    grasping = threading.Event()
    pid = cell.fleet.pids()["gripper"]

    def on_feedback(fb: ObjectGrabberFeedback) -> None:
        if fb.stage == "descend" and "descend" not in stages:
            os.kill(pid, signal.SIGSTOP)  # GRASP will queue in the frozen gripper
        if fb.stage == "grasp":
            grasping.set()
        stages.append(fb.stage)

    try:
        goal = cell.grabber_client().send_goal(
            ObjectGrabberGoal(int(ActionCode.GRAB_OBJECT), 1000, PICK), on_feedback
        )
        assert grasping.wait(60)
        vacuum = HardwareClient(cell.session, cell.name).vacuum(True)
        assert vacuum.holding == "toy_block", vacuum
        outcome = goal.result(timeout=30)
        assert outcome.result.return_code == GrabberReturn.GRIPPER_FAILURE, outcome
        assert "backed off" in outcome.result.message, outcome.result.message
        assert "DROPOFF_OBJECT" in outcome.result.message, outcome.result.message
        assert cell.block_z() > BLOCK_START[2] + 0.05, "the held block was not lifted clear"
    finally:
        os.kill(pid, signal.SIGCONT)
    cell.fleet.wait_state("gripper", "ready", 30)
    assert GripperClient(cell.session, cell.name).holding()
    grab_ok(cell)


def test_cancel_during_the_descent(cell: Cell) -> None:
    """Cancelled just before the cup reaches the block: CANCELED, the gripper backs off and
    holds nothing; the waiting pose, a grab and a drop-off follow."""
    cell.reset()  # the fault's starting point, not a repair
    low = threading.Event()
    goal = cell.grabber_client().send_goal(
        ObjectGrabberGoal(int(ActionCode.GRAB_OBJECT), 1000, PICK, speed_factor=SLOW),
        lambda fb: low.set() if fb.stage == "descend" and fb.progress >= 0.64 else None,
    )
    assert low.wait(120)
    goal.cancel()
    outcome = goal.result(timeout=60)
    assert outcome.status == GoalStatus.CANCELED, outcome
    assert "backed off" in outcome.result.message, outcome.result.message
    assert "holding nothing" in outcome.result.message, outcome.result.message
    assert not GripperClient(cell.session, cell.name).holding()
    assert cell.block_z() == pytest.approx(BLOCK_START[2], abs=0.003)
    grab_ok(cell)


def test_cancel_at_the_grasp(cell: Cell) -> None:
    """Cancelled as the gripper grasps: before the depart starts the block is let go where it
    lies and the gripper backs off; once the depart has begun it backs off holding the block
    and says to drop it off. Either way the next goals succeed."""
    cell.reset()  # the fault's starting point, not a repair
    sent: list[Any] = []

    def on_feedback(fb: ObjectGrabberFeedback) -> None:
        if fb.stage == "grasp" and sent:
            sent[0].cancel()

    goal = cell.grabber_client().send_goal(
        ObjectGrabberGoal(int(ActionCode.GRAB_OBJECT), 1000, PICK), on_feedback
    )
    sent.append(goal)
    outcome = goal.result(timeout=60)
    assert outcome.status == GoalStatus.CANCELED, outcome
    message = outcome.result.message
    assert "backed off" in message, message
    if GripperClient(cell.session, cell.name).holding():
        assert "DROPOFF_OBJECT" in message, message
        assert cell.block_z() > BLOCK_START[2] + 0.05
    else:
        assert "released" in message and "holding nothing" in message, message
        assert cell.block_z() == pytest.approx(BLOCK_START[2], abs=0.003)
    grab_ok(cell)


def test_gripper_id_cannot_change_while_the_fleet_runs(cell: Cell) -> None:
    """An unknown (or any) gripper_id set while running is refused: ``param get`` keeps what
    the grabber uses, and a restarted grabber still works."""
    from objectgrabber.bus.errors import ServiceError
    from objectgrabber.bus.service import ServiceClient

    key = f"grabber/{cell.name}/params/gripper_id"
    for value in (99, -1, 2**63 - 1):
        with pytest.raises(ServiceError) as refused:
            ServiceClient[Any](cell.session, key + "/set").call({"value": value})
        assert refused.value.code == "read_only_param"
    assert ServiceClient[Any](cell.session, key).call(None)["value"] == 1
    pid = cell.fleet.pids()["object_grabber"]
    os.kill(pid, signal.SIGKILL)
    wait_restarted(cell.fleet, "object_grabber", pid, RESTART_BOUND)
    grab_ok(cell)


def test_straddle_while_holding_is_refused(cell: Cell) -> None:
    """STRADDLE opens the gripper: while holding it is refused and the block stays held."""
    grabber = ObjectGrabber(cell.session, cell.name, timeout=60)
    assert grabber.move_to_waiting_pose().return_code == 0
    lying = SimClient(cell.session, cell.name).get_model_state("toy_block")
    assert grabber.grab(1000, PoseStamped(lying, Header("world"))).return_code == 0
    with pytest.raises(TaskFailed) as refused:
        grabber.send(ObjectGrabberGoal(int(ActionCode.STRADDLE_OBJECT), 1000, PLACE))
    assert refused.value.name == "GRIPPER_FAILURE" and "DROPOFF_OBJECT" in refused.value.message
    assert GripperClient(cell.session, cell.name).holding()
    assert cell.block_z() > BLOCK_START[2] + 0.08
    grab_ok(cell)


# ---------------------------------------------------------------- the supervisor (last)


def test_no_process_outlives_a_killed_supervisor(cell: Cell) -> None:
    """kill -9 of the supervisor: services and router get SIGTERM (parent-death signal) and
    exit; nothing holds the port afterwards."""
    assert cell.fleet.supervisor_pid is not None
    router = cell.fleet.router_pid
    assert router is not None
    zygote = cell.fleet.zygote_pid
    assert zygote is not None
    pids = [cell.fleet.supervisor_pid, router, zygote, *cell.fleet.pids().values()]
    services = load_fleet("ur10").services  # the file the cell was started from
    assert len(pids) == 3 + len(services)  # supervisor, its router, its zygote, every service
    os.kill(cell.fleet.supervisor_pid, signal.SIGKILL)
    killed = time.monotonic()
    wait_for(lambda: not [p for p in pids if _alive(p)], 15, "every process gone")
    TIMES["supervisor killed: every process gone after"] = time.monotonic() - killed
    port = int(cell.fleet.endpoint.rsplit(":", 1)[1])
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        # nothing listens there any more (REUSEADDR: the closed connections' TIME_WAIT stays)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))
        s.listen()


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie child of ours counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False

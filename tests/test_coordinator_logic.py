"""The coordinator's logic in process, against a scripted cell (no bus, no simulator).

A fake object finder sees a dictionary of object poses; a fake object grabber moves them when a
grab and a drop-off succeed, or fails as a test scripts it. Fast: no process is started.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import pytest

from objectgrabber.placement import yaw_of
from objectgrabber.sdk import object_pose
from robots.catalogue import load_object_catalogue
from schemas.codes import (
    ActionCode,
    GrabberReturn,
    ManipFeedback,
    ManipReturn,
    ManipTask,
    PerceptionSource,
)
from schemas.coordinator import CoordinatorFeedback, CoordinatorGoal
from schemas.geometry import PoseStamped
from schemas.object_finder import FindReply, FoundObject
from schemas.object_grabber import ObjectGrabberFeedback, ObjectGrabberGoal, ObjectGrabberResult
from services.coordinator.errors import ManipFailure, TaskCancelled
from services.coordinator.layers import GrabberOutcome
from services.coordinator.tasks import STAGES, Coordinator, Progress

BLOCK = 1000
CAN = 1001
PICK = object_pose(0.55, -0.30, 0.7925, yaw=2.0)
PLACE = object_pose(0.62, -0.10, 0.7925, yaw=math.pi)


@dataclass
class FakeHandle:
    """What the action server hands an execute callback."""

    goal: CoordinatorGoal
    goal_id: str = "00000000-0000-4000-8000-000000000000"
    cancel_event: threading.Event = field(default_factory=threading.Event)
    feedback: list[CoordinatorFeedback] = field(default_factory=list)

    @property
    def cancel_requested(self) -> bool:
        return self.cancel_event.is_set()

    def publish_feedback(self, feedback: CoordinatorFeedback) -> None:
        self.feedback.append(feedback)


@dataclass
class FakeCell:
    """Object poses the finder sees; a grabber whose outcome a test can script."""

    seen: dict[str, tuple[int, PoseStamped]] = field(default_factory=dict)
    held: str | None = None
    #: action code -> scripted results, used first to last (then success)
    script: dict[int, list[tuple[int, bool]]] = field(default_factory=dict)
    #: what a drop-off does to the pose asked (default: puts the object exactly there)
    placement: Callable[[PoseStamped], PoseStamped] = lambda pose: pose
    #: run when a grab fails (e.g. the object is bumped away)
    on_failed_grab: Callable[[FakeCell], None] = lambda cell: None
    finds: list[int] = field(default_factory=list)
    goals: list[ObjectGrabberGoal] = field(default_factory=list)
    hidden_until_prepose: bool = False

    def find(self, object_id: int, surface_ht: float | None = None) -> FindReply:
        self.finds.append(object_id)
        if object_id not in (BLOCK, CAN, 1002, 0):
            return FindReply(2, message=f"no shape for {object_id}")
        if self.hidden_until_prepose:
            return FindReply(0, message="0 clusters on the surface at z 0.775")
        found = [
            FoundObject(oid, pose, 0.001)
            for name, (oid, pose) in self.seen.items()
            if name != self.held and oid == object_id
        ]
        if not found:
            return FindReply(0, message="2 clusters on the surface, none matches")
        return FindReply(1, found[0].object_pose, found, 0.775, "found")

    def grabber(
        self,
        goal: ObjectGrabberGoal,
        cancel: threading.Event,
        feedback: Callable[[ObjectGrabberFeedback], None],
        failure: ManipReturn,
    ) -> GrabberOutcome:
        self.goals.append(goal)
        feedback(ObjectGrabberFeedback("plan", 0.0))
        scripted = self.script.get(goal.action_code, [])
        code, past_planning = scripted.pop(0) if scripted else (0, True)
        if past_planning:
            feedback(ObjectGrabberFeedback("approach", 0.5))
        if cancel.is_set():
            raise TaskCancelled("cancelled; object grabber: stopped", 8)
        if code == 0:
            self._apply(goal)
        elif goal.action_code == ActionCode.GRAB_OBJECT:
            self.on_failed_grab(self)
        return GrabberOutcome(ObjectGrabberResult(code, f"scripted {code}"), past_planning)

    def _apply(self, goal: ObjectGrabberGoal) -> None:
        if goal.action_code == ActionCode.MOVE_TO_WAITING_POSE:
            self.hidden_until_prepose = False
        if goal.action_code == ActionCode.GRAB_OBJECT:
            assert goal.object_frame is not None
            self.held = min(
                (n for n, (oid, _) in self.seen.items() if oid == goal.object_id),
                key=lambda n: _dist(self.seen[n][1], goal.object_frame),  # type: ignore[arg-type]
            )
        if goal.action_code == ActionCode.DROPOFF_OBJECT:
            assert self.held is not None and goal.object_frame is not None
            oid, _ = self.seen[self.held]
            self.seen[self.held] = (oid, self.placement(goal.object_frame))
            self.held = None


def _dist(a: PoseStamped, b: PoseStamped) -> float:
    pa, pb = a.pose.position, b.pose.position
    return math.dist((pa.x, pa.y, pa.z), (pb.x, pb.y, pb.z))


@pytest.fixture(scope="module")
def objects() -> Any:
    return load_object_catalogue()


def run(
    cell: FakeCell, objects: Any, goal: CoordinatorGoal, cancel: bool = False
) -> tuple[Any, FakeHandle]:
    handle = FakeHandle(goal)
    if cancel:
        handle.cancel_event.set()
    result = Coordinator(cell, objects).run(handle)  # type: ignore[arg-type]
    return result, handle


def manip(**kwargs: Any) -> CoordinatorGoal:
    return CoordinatorGoal(int(ManipTask.MANIP_OBJECT), BLOCK, dropoff_frame=PLACE, **kwargs)


def test_manip_object_finds_grabs_drops_off_and_looks_again(objects: Any) -> None:
    cell = FakeCell(seen={"toy_block": (BLOCK, PICK)})
    result, handle = run(cell, objects, manip())
    assert result.manip_return_code == ManipReturn.MANIP_SUCCESS, result.message
    assert result.object_grabber_return_code == 0 and result.object_finder_return_code == 1
    assert result.object_pose == PLACE
    assert [g.action_code for g in cell.goals] == [
        ActionCode.GRAB_OBJECT,
        ActionCode.DROPOFF_OBJECT,
        ActionCode.MOVE_TO_WAITING_POSE,
    ]
    assert cell.goals[0].object_frame == PICK and cell.goals[1].object_frame == PLACE
    statuses = [fb.feedback_status for fb in handle.feedback]
    order = [
        ManipFeedback.RECEIVED_NEW_TASK,
        ManipFeedback.PERCEPTION_BUSY,
        ManipFeedback.PICKUP_PLANNING_BUSY,
        ManipFeedback.PICKUP_MOTION_BUSY,
        ManipFeedback.PICKUP_SUCCESSFUL,
        ManipFeedback.DROPOFF_PLANNING_BUSY,
        ManipFeedback.DROPOFF_MOTION_BUSY,
        ManipFeedback.PREPOSE_MOVE_BUSY,
        ManipFeedback.PERCEPTION_BUSY,
        ManipFeedback.COMPLETED_DROPOFF,
    ]
    remaining = iter(statuses)
    assert all(status in remaining for status in order), statuses  # order is a subsequence
    progress = [fb.progress for fb in handle.feedback]
    assert progress == sorted(progress) and progress[-1] == 1.0


def test_a_drop_off_that_ends_off_target_is_failed_dropoff_with_the_distance(
    objects: Any,
) -> None:
    def off_by_2cm(pose: PoseStamped) -> PoseStamped:
        p = pose.pose.position
        return object_pose(p.x + 0.02, p.y, p.z, yaw=yaw_of(pose.pose))

    cell = FakeCell(seen={"toy_block": (BLOCK, PICK)}, placement=off_by_2cm)
    result, _ = run(cell, objects, manip())
    assert result.manip_return_code == ManipReturn.FAILED_DROPOFF
    assert "20.0 mm" in result.message
    assert result.object_pose is not None and result.object_pose.pose.position.x == pytest.approx(
        PLACE.pose.position.x + 0.02
    )


def test_a_half_turn_of_the_block_is_no_yaw_error(objects: Any) -> None:
    def turned(pose: PoseStamped) -> PoseStamped:
        p = pose.pose.position
        return object_pose(p.x, p.y, p.z, yaw=yaw_of(pose.pose) + math.pi)

    cell = FakeCell(seen={"toy_block": (BLOCK, PICK)}, placement=turned)
    result, _ = run(cell, objects, manip())
    assert result.manip_return_code == ManipReturn.MANIP_SUCCESS, result.message


def test_losing_the_object_on_the_way_is_dropped_object(objects: Any) -> None:
    cell = FakeCell(
        seen={"toy_block": (BLOCK, PICK)},
        script={
            int(ActionCode.DROPOFF_OBJECT): [(GrabberReturn.FAILED_OBJECT_NOT_IN_GRIPPER, True)]
        },
    )
    result, _ = run(cell, objects, manip())
    assert result.manip_return_code == ManipReturn.DROPPED_OBJECT
    assert result.object_grabber_return_code == GrabberReturn.FAILED_OBJECT_NOT_IN_GRIPPER


@pytest.mark.parametrize(
    ("code", "past_planning", "expected"),
    [
        (GrabberReturn.FAILED_CANNOT_REACH, False, ManipReturn.FAILED_PICKUP_PLAN),
        (GrabberReturn.FAILED_CANNOT_APPROACH, True, ManipReturn.FAILED_PICKUP),
        (GrabberReturn.GRIPPER_FAILURE, True, ManipReturn.FAILED_PICKUP),
    ],
)
def test_grab_failures_map_to_pickup_codes(
    objects: Any, code: GrabberReturn, past_planning: bool, expected: ManipReturn
) -> None:
    cell = FakeCell(
        seen={"toy_block": (BLOCK, PICK)},
        script={int(ActionCode.GRAB_OBJECT): [(code, past_planning)]},
    )
    result, _ = run(cell, objects, manip())
    assert result.manip_return_code == expected, result.message
    assert result.object_grabber_return_code == code
    grabs = [g for g in cell.goals if g.action_code == ActionCode.GRAB_OBJECT]
    assert len(grabs) == 1, "the object did not move: no retry"


def test_a_grab_that_failed_because_the_object_moved_is_tried_again_where_it_is(
    objects: Any,
) -> None:
    bumped = object_pose(0.60, -0.25, 0.7925, yaw=1.0)

    def bump(cell: FakeCell) -> None:
        cell.seen["toy_block"] = (BLOCK, bumped)

    cell = FakeCell(
        seen={"toy_block": (BLOCK, PICK)},
        script={int(ActionCode.GRAB_OBJECT): [(GrabberReturn.FAILED_OBJECT_NOT_IN_GRIPPER, True)]},
        on_failed_grab=bump,
    )
    result, _ = run(cell, objects, manip())
    assert result.manip_return_code == ManipReturn.MANIP_SUCCESS, result.message
    grabs = [g for g in cell.goals if g.action_code == ActionCode.GRAB_OBJECT]
    assert [g.object_frame for g in grabs] == [PICK, bumped]


def test_an_unknown_object_code_is_failed_perception_with_the_finders_code(
    objects: Any,
) -> None:
    cell = FakeCell(seen={"toy_block": (BLOCK, PICK)})
    result, _ = run(cell, objects, CoordinatorGoal(int(ManipTask.GET_PICKUP_POSE), 4242))
    assert result.manip_return_code == ManipReturn.FAILED_PERCEPTION
    assert result.object_finder_return_code == 2
    assert cell.goals == []


def test_an_object_not_seen_is_looked_for_again_with_the_arm_out_of_the_way(
    objects: Any,
) -> None:
    cell = FakeCell(seen={"toy_block": (BLOCK, PICK)}, hidden_until_prepose=True)
    result, _ = run(cell, objects, CoordinatorGoal(int(ManipTask.GET_PICKUP_POSE), BLOCK))
    assert result.manip_return_code == ManipReturn.MANIP_SUCCESS, result.message
    assert result.object_pose == PICK
    assert [g.action_code for g in cell.goals] == [ActionCode.MOVE_TO_WAITING_POSE]


def test_nothing_there_is_failed_perception_and_nothing_moves_but_the_view_clearing(
    objects: Any,
) -> None:
    cell = FakeCell(seen={})
    result, _ = run(cell, objects, manip())
    assert result.manip_return_code == ManipReturn.FAILED_PERCEPTION
    assert "none matches" in result.message
    assert [g.action_code for g in cell.goals] == [ActionCode.MOVE_TO_WAITING_POSE]


def test_stacking_puts_the_block_on_top_of_the_other_one(objects: Any) -> None:
    below = object_pose(0.65, -0.15, 0.7925, yaw=0.3)
    cell = FakeCell(seen={"toy_block": (BLOCK, PICK), "block_2": (BLOCK, below)})
    result, _ = run(
        cell, objects, CoordinatorGoal(int(ManipTask.MANIP_OBJECT), BLOCK, stack_on=BLOCK)
    )
    assert result.manip_return_code == ManipReturn.MANIP_SUCCESS, result.message
    dropoff = next(g for g in cell.goals if g.action_code == ActionCode.DROPOFF_OBJECT)
    assert dropoff.object_frame is not None
    placed = dropoff.object_frame.pose
    assert placed.position.x == pytest.approx(0.65) and placed.position.y == pytest.approx(-0.15)
    assert placed.position.z == pytest.approx(0.7925 + 0.035)
    assert yaw_of(placed) == pytest.approx(0.3)


def test_stacking_with_nothing_to_stack_on_fails_before_anything_moves(objects: Any) -> None:
    cell = FakeCell(seen={"toy_block": (BLOCK, PICK)})
    result, _ = run(
        cell, objects, CoordinatorGoal(int(ManipTask.MANIP_OBJECT), BLOCK, stack_on=BLOCK)
    )
    assert result.manip_return_code == ManipReturn.FAILED_PERCEPTION
    assert "besides the one to be moved" in result.message
    assert cell.goals == []


def test_blind_manip_takes_the_pickup_frame_as_given(objects: Any) -> None:
    cell = FakeCell(seen={"toy_block": (BLOCK, PICK)})
    goal = CoordinatorGoal(
        int(ManipTask.MANIP_OBJECT),
        BLOCK,
        int(PerceptionSource.BLIND_MANIP),
        pickup_frame=PICK,
        dropoff_frame=PLACE,
    )
    result, _ = run(cell, objects, goal)
    assert result.manip_return_code == ManipReturn.MANIP_SUCCESS, result.message
    assert cell.finds == []
    assert "not checked" in result.message


def test_a_cancelled_goal_is_aborted_and_moves_nothing_more(objects: Any) -> None:
    cell = FakeCell(seen={"toy_block": (BLOCK, PICK)})
    result, _ = run(cell, objects, manip(), cancel=True)
    assert result.manip_return_code == ManipReturn.ABORTED
    assert cell.goals == []


@pytest.mark.parametrize(
    "goal",
    [
        CoordinatorGoal(99),
        CoordinatorGoal(int(ManipTask.MANIP_OBJECT), BLOCK, perception_source=7),
        CoordinatorGoal(int(ManipTask.MANIP_OBJECT), BLOCK, stack_on=4242),
        CoordinatorGoal(int(ManipTask.MANIP_OBJECT), BLOCK),
        CoordinatorGoal(int(ManipTask.CART_MOVE_TO_GRIPPER_POSE)),
    ],
)
def test_goals_that_cannot_be_done_fail_with_a_reason_and_move_nothing(
    objects: Any, goal: CoordinatorGoal
) -> None:
    cell = FakeCell(seen={"toy_block": (BLOCK, PICK)})
    result, _ = run(cell, objects, goal)
    assert result.manip_return_code != ManipReturn.MANIP_SUCCESS
    assert result.message
    assert cell.goals == []


def test_every_task_has_stages_that_add_up_to_one() -> None:
    for task, stages in STAGES.items():
        assert sum(share for _, share in stages) == pytest.approx(1.0), task.name
        assert Progress(stages).at(stages[-1][0], 1.0) == pytest.approx(1.0)


def test_manip_failure_carries_its_code_name() -> None:
    assert str(ManipFailure(ManipReturn.FAILED_MOVE, "x")) == "FAILED_MOVE: x"


def test_an_object_that_ended_off_target_is_placed_once_more(objects: Any) -> None:
    """The first drop-off ends 4° off (the fingers let the block turn): the coordinator picks
    it up where it sees it and places it again; the result says so."""
    placements = iter([4.0, 0.0])

    def turned_once(pose: PoseStamped) -> PoseStamped:
        p = pose.pose.position
        return object_pose(p.x, p.y, p.z, yaw=yaw_of(pose.pose) + math.radians(next(placements)))

    cell = FakeCell(seen={"toy_block": (BLOCK, PICK)}, placement=turned_once)
    result, _ = run(cell, objects, manip())
    assert result.manip_return_code == ManipReturn.MANIP_SUCCESS, result.message
    assert "placed a second time" in result.message and "4.0°" in result.message
    codes = [g.action_code for g in cell.goals]
    assert codes.count(ActionCode.GRAB_OBJECT) == 2 and codes.count(ActionCode.DROPOFF_OBJECT) == 2
    assert cell.goals[3].object_frame is not None  # the second grab: where it was seen
    turn = yaw_of(cell.goals[3].object_frame.pose) - yaw_of(PLACE.pose)
    assert math.remainder(turn, 2 * math.pi) == pytest.approx(math.radians(4.0))

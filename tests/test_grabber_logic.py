"""The object grabber's logic in process, against a scripted fake of the layers below.

No router, no processes: :class:`Grabber` takes its :class:`Layers`, and :class:`FakeLayers`
answers as manip_query, the gripper and cart_move would, following a script (which options fail
to plan at which depth, whether GRASP holds, whether execution waits for a cancel). Each call is
recorded, so the tests check what the grabber asked for and in what order.

The fake's relative poses encode what they are: ``X_grip_obj`` of strategy s, option i, motion
depth d (0 approach, 1 grasp, 2 depart) is a pure translation (100 s + i, d, 0); for an object
at the identity the gripper target is its inverse, so a planning request names its option.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import pytest

from objectgrabber.bus.action import GoalHandle
from schemas.cart_move import CartMoveFeedback, CartMoveGoal, CartMoveResult
from schemas.codes import ActionCode, CartCommand, CartReturn, GrabberReturn, GripperCommand
from schemas.geometry import Header, Point, Pose, PoseStamped, Quaternion
from schemas.gripper import GripperReply
from schemas.manip_query import ManipQueryReply
from schemas.object_grabber import ObjectGrabberFeedback, ObjectGrabberGoal, ObjectGrabberResult
from services.object_grabber.errors import Cancelled
from services.object_grabber.layers import Layers
from services.object_grabber.progress import STAGES
from services.object_grabber.tasks import Grabber

OBJECT = PoseStamped(Pose(Point(0.0, 0.0, 0.0), Quaternion(0.0, 0.0, 0.0, 1.0)), Header())
DEPTH_FAILURES = {
    0: GrabberReturn.FAILED_CANNOT_REACH,  # not even the approach plans
    1: GrabberReturn.FAILED_CANNOT_REACH_GRASP_POSE,
    2: GrabberReturn.FAILED_CANNOT_REACH_DEPART_POSE,
}
_QUERY_DEPTH = {10: 1, 11: 0, 12: 2}  # GET_GRASP / GET_APPROACH / GET_DEPART_POSE_TRANSFORMS


def _relative(strategy: int, option: int, depth: int) -> Pose:
    return Pose(Point(100.0 * strategy + option, float(depth), 0.0), Quaternion(0.0, 0.0, 0.0, 1.0))


@dataclass
class FakeLayers:
    """A scripted manip_query, gripper and cart_move (see the module docstring)."""

    #: Strategy → number of pose options, in manip_query's order (preferred first).
    strategies: dict[int, int] = field(default_factory=lambda: {0: 2})
    #: (strategy, option) → the depth at which its planning fails.
    refuse: dict[tuple[int, int], int] = field(default_factory=dict)
    grasp_holds: bool = True
    holding: bool = False
    #: Execution blocks until cancelled (at most 5 s).
    execute_waits_for_cancel: bool = False
    gripper_id: int = 1
    planned: list[tuple[int, int, int]] = field(default_factory=list)  # (strategy, option, depth)
    executed: list[str] = field(default_factory=list)
    gripper_commands: list[GripperCommand] = field(default_factory=list)
    executing: threading.Event = field(default_factory=threading.Event)
    requests: int = 0  # cart_move planning requests
    _plans: int = 0

    # -- manip_query
    def manip_soon(
        self, object_id: int, query_codes: Sequence[int], grasp_option: int = 0
    ) -> Callable[[], list[ManipQueryReply]]:
        replies = [self._manip(code, grasp_option) for code in query_codes]
        return lambda: replies

    def manip_all(
        self, object_id: int, query_codes: Sequence[int], grasp_option: int = 0
    ) -> list[ManipQueryReply]:
        return self.manip_soon(object_id, query_codes, grasp_option)()

    def _manip(self, code: int, strategy: int) -> ManipQueryReply:
        if code == 1:  # GRASP_STRATEGY_OPTIONS_QUERY
            return ManipQueryReply(True, list(self.strategies))
        depth = _QUERY_DEPTH[code]
        count = self.strategies.get(strategy, 0)
        return ManipQueryReply(count > 0, [], [_relative(strategy, i, depth) for i in range(count)])

    # -- gripper
    def gripper_soon(self, cmd_code: int) -> Callable[[], GripperReply]:
        reply = self.gripper(cmd_code)
        return lambda: reply

    def gripper(self, cmd_code: int) -> GripperReply:
        cmd = GripperCommand(cmd_code)
        self.gripper_commands.append(cmd)
        if cmd == GripperCommand.GRASP:
            self.holding = self.grasp_holds
        elif cmd == GripperCommand.RELEASE:
            self.holding = False
        success = self.holding if cmd in (GripperCommand.GRASP, GripperCommand.TEST_GRASP) else True
        return GripperReply(success, self.holding)

    # -- cart_move
    def cart(self, goal: CartMoveGoal) -> CartMoveResult:
        if goal.command_code == CartCommand.PLAN_PATH_CURRENT_TO_WAITING_POSE:
            return self._plan_result()
        if goal.command_code == CartCommand.GET_TOOL_POSE:  # not known: never near the object
            return CartMoveResult(CartReturn.SUCCESS, "tool pose unknown")
        self.requests += 1
        if goal.then:  # one request for a task's motions, each from the previous end
            plans: list[CartMoveResult] = []
            for step in [goal, *goal.then]:
                assert step.q_start == [], "chained motions plan from the previous end"
                result = self._plan(step)
                if result.return_code != CartReturn.SUCCESS:
                    return CartMoveResult(result.return_code, result.message, plans=plans)
                plans.append(result)
            ids = "+".join(p.plan_id for p in plans)
            return CartMoveResult(CartReturn.SUCCESS, "", ids, 3.0, plans[-1].q_arm, plans=plans)
        result = self._plan(goal)
        depth = self.planned[-1][2]
        assert (goal.q_start == []) == (depth == 0), "later motions plan from the previous end"
        return result

    def _plan(self, goal: CartMoveGoal) -> CartMoveResult:
        assert goal.des_pose_gripper is not None
        target = goal.des_pose_gripper.pose.position
        marker, depth = round(-target.x), round(-target.y)
        key = (marker // 100, marker % 100)
        self.planned.append((*key, depth))
        if self.refuse.get(key, 99) <= depth:
            return CartMoveResult(CartReturn.PATH_NOT_VALID, "in collision")
        return self._plan_result()

    def _plan_result(self) -> CartMoveResult:
        self._plans += 1
        return CartMoveResult(CartReturn.SUCCESS, "", f"p{self._plans}", 1.0, [0.1 * self._plans])

    def execute(
        self,
        plan_id: str,
        cancel: threading.Event,
        on_feedback: Callable[[CartMoveFeedback], None] | None = None,
    ) -> CartMoveResult:
        self.executed.append(plan_id)
        self.executing.set()
        if self.execute_waits_for_cancel and cancel.wait(5.0):
            raise Cancelled("cancelled while the arm moved; stopped in 0.1 s")
        for progress in (0.25, 0.5, 0.75, 1.0):
            if on_feedback is not None:
                on_feedback(CartMoveFeedback(progress))
        return CartMoveResult(CartReturn.SUCCESS, "", plan_id)

    def cart_ok(self, result: CartMoveResult) -> bool:
        return result.return_code == CartReturn.SUCCESS


class FakeHandle:
    """What the action server hands the grabber: the goal, a cancel event, feedback."""

    def __init__(self, goal: ObjectGrabberGoal) -> None:
        self.goal = goal
        self.goal_id = "00000000-0000-4000-8000-000000000000"
        self.cancel_event = threading.Event()
        self.feedback: list[ObjectGrabberFeedback] = []

    @property
    def cancel_requested(self) -> bool:
        return self.cancel_event.is_set()

    def publish_feedback(self, feedback: Any) -> None:
        self.feedback.append(feedback)


def run(layers: FakeLayers, goal: ObjectGrabberGoal, grabber: Grabber | None = None) -> Any:
    """Run one goal in process; returns (result, handle)."""
    grabber = grabber or Grabber(cast(Layers, layers))
    handle = FakeHandle(goal)
    result = grabber.run(cast(GoalHandle[ObjectGrabberGoal], handle))
    return result, handle


def grab(grasp_option: int = 0) -> ObjectGrabberGoal:
    return ObjectGrabberGoal(ActionCode.GRAB_OBJECT, 1000, OBJECT, grasp_option)


def test_a_grab_plans_all_three_motions_before_it_moves_and_succeeds() -> None:
    layers = FakeLayers()
    result, _ = run(layers, grab())
    assert result.return_code == GrabberReturn.SUCCESS, result
    assert layers.planned == [(0, 0, 0), (0, 0, 1), (0, 0, 2)]
    assert layers.requests == 1  # the three motions in one cart_move request (then)
    assert layers.executed == ["p1+p2", "p3"]  # approach and descent as one chain, then depart
    assert layers.holding and result.computed_move_time == pytest.approx(3.0)


def test_options_are_tried_in_order_preferred_strategy_first() -> None:
    layers = FakeLayers(strategies={0: 2, 1: 2}, refuse={(1, 0): 0, (1, 1): 1, (0, 0): 2})
    result, _ = run(layers, grab(grasp_option=1))
    assert result.return_code == GrabberReturn.SUCCESS
    tried = [(s, i) for s, i, depth in layers.planned if depth == 0]
    assert tried == [(1, 0), (1, 1), (0, 0), (0, 1)]
    assert "strategy 0, option 1" in result.message


@pytest.mark.parametrize("depth", [0, 1, 2])
def test_the_failure_code_says_how_deep_planning_got(depth: int) -> None:
    layers = FakeLayers(strategies={0: 2}, refuse={(0, 0): depth, (0, 1): depth})
    result, _ = run(layers, grab())
    assert result.return_code == DEPTH_FAILURES[depth], result
    assert layers.executed == [] and not layers.holding  # nothing moved
    assert GripperCommand.RELEASE in layers.gripper_commands  # opened while planning


def test_the_deepest_failure_of_all_options_is_reported() -> None:
    layers = FakeLayers(strategies={0: 2}, refuse={(0, 0): 2, (0, 1): 0})
    result, _ = run(layers, grab())
    assert result.return_code == GrabberReturn.FAILED_CANNOT_REACH_DEPART_POSE
    assert "option 0" in result.message and "option 1" in result.message


def test_feedback_follows_the_stage_table_and_only_goes_forward() -> None:
    layers = FakeLayers()
    _, handle = run(layers, grab())
    stages = STAGES[ActionCode.GRAB_OBJECT]
    seen = [f.stage for f in handle.feedback]
    expected = ["plan", "open", "approach", "descend", "grasp", "verify", "depart", "done"]
    assert list(dict.fromkeys(seen)) == expected
    progress = [f.progress for f in handle.feedback]
    assert progress == sorted(progress) and progress[-1] == 1.0
    for f in handle.feedback:
        stage = stages[f.stage]
        assert stage.start <= f.progress <= stage.start + stage.span + 1e-9


def test_nothing_held_after_grasp_releases_and_backs_off() -> None:
    layers = FakeLayers(grasp_holds=False)
    result, handle = run(layers, grab())
    assert result.return_code == GrabberReturn.FAILED_OBJECT_NOT_IN_GRIPPER
    assert "released and backed off" in result.message
    after_grasp = layers.gripper_commands[layers.gripper_commands.index(GripperCommand.GRASP) :]
    assert after_grasp[:2] == [GripperCommand.GRASP, GripperCommand.RELEASE]
    assert layers.executed == ["p1+p2", "p3"]  # the depart motion, run as the back-off
    assert "back off" in [f.stage for f in handle.feedback] and not layers.holding


def test_a_cancel_while_the_arm_moves_ends_cancelled_saying_what_is_held() -> None:
    layers = FakeLayers(execute_waits_for_cancel=True)
    grabber = Grabber(cast(Layers, layers))
    handle = FakeHandle(grab())
    results: list[ObjectGrabberResult] = []
    worker = threading.Thread(
        target=lambda: results.append(grabber.run(cast(GoalHandle[ObjectGrabberGoal], handle)))
    )
    worker.start()
    assert layers.executing.wait(5.0)
    handle.cancel_event.set()
    worker.join(5.0)
    assert results and results[0].return_code == GrabberReturn.OBJECT_GRABBER_CANCELLED
    assert "holding nothing" in results[0].message
    assert GripperCommand.GRASP not in layers.gripper_commands


def test_a_cancel_before_a_stage_stops_there() -> None:
    layers = FakeLayers()
    handle = FakeHandle(grab())
    handle.cancel_event.set()
    result = Grabber(cast(Layers, layers)).run(cast(GoalHandle[ObjectGrabberGoal], handle))
    assert result.return_code == GrabberReturn.OBJECT_GRABBER_CANCELLED
    assert "before plan" in result.message and layers.planned == []


def test_grab_then_dropoff_reuses_the_chosen_option() -> None:
    layers = FakeLayers(strategies={0: 2}, refuse={(0, 0): 0})
    grabber = Grabber(cast(Layers, layers))
    assert run(layers, grab(), grabber)[0].return_code == GrabberReturn.SUCCESS
    layers.planned.clear()
    layers.refuse.clear()
    place = ObjectGrabberGoal(ActionCode.DROPOFF_OBJECT, 1000, OBJECT)
    result, handle = run(layers, place, grabber)
    assert result.return_code == GrabberReturn.SUCCESS, result
    assert layers.planned[0] == (0, 1, 0)  # the option it holds the object with
    assert not layers.holding and handle.feedback[-1].progress == 1.0


def test_a_dropoff_with_nothing_held_moves_nothing() -> None:
    layers = FakeLayers()
    result, _ = run(layers, ObjectGrabberGoal(ActionCode.DROPOFF_OBJECT, 1000, OBJECT))
    assert result.return_code == GrabberReturn.FAILED_OBJECT_NOT_IN_GRIPPER
    assert layers.planned == [] and layers.executed == []


def test_a_grab_while_holding_is_refused() -> None:
    layers = FakeLayers(holding=True)
    result, _ = run(layers, grab())
    assert result.return_code == GrabberReturn.GRIPPER_FAILURE
    assert layers.executed == [] and layers.holding


def test_no_strategy_and_unknown_action_codes_are_the_grabbers_own() -> None:
    result, _ = run(FakeLayers(strategies={}), grab())
    assert result.return_code == GrabberReturn.NO_KNOWN_GRASP_OPTIONS_THIS_GRIPPER_AND_OBJECT
    result, _ = run(FakeLayers(), ObjectGrabberGoal(77))
    assert (
        result.return_code == GrabberReturn.ACTION_CODE_UNKNOWN and "GRAB_OBJECT" in result.message
    )


def test_speed_factors_multiply() -> None:
    layers = FakeLayers()
    grabber = Grabber(cast(Layers, layers))
    run(layers, ObjectGrabberGoal(ActionCode.SET_SPEED_FACTOR, speed_factor=0.5), grabber)
    asked: list[float] = []
    plain_cart = layers.cart

    def cart(goal: CartMoveGoal) -> CartMoveResult:
        asked.append(goal.speed_factor)
        return plain_cart(goal)

    layers.cart = cart  # type: ignore[method-assign]
    goal = ObjectGrabberGoal(ActionCode.MOVE_TO_WAITING_POSE, speed_factor=0.5)
    result, _ = run(layers, goal, grabber)
    assert result.return_code == GrabberReturn.SUCCESS and asked == [0.25]


def test_the_documented_stages_are_the_table() -> None:
    text = (Path(__file__).resolve().parents[1] / "docs" / "interfaces.md").read_text()
    rows = {line.split("|")[1].strip(): line for line in text.splitlines() if line.count("|") == 3}

    def number(x: float) -> str:
        return f"{x:g}"

    for task, stages in STAGES.items():
        row = rows[task.name]
        for stage in stages.values():
            end = f"–{number(stage.start + stage.span)}" if stage.span else ""
            assert f"{stage.name} {number(stage.start)}{end}" in row, (task.name, stage)

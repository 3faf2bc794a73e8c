"""The object grabber's tasks: GRAB, DROPOFF, STRADDLE, waiting pose, Cartesian goal, speed.

A grab tries grasp strategies × pose options in preference order and takes the first whose
approach, grasp and depart motions are all planned (one cart_move request per option, the
motions chained with ``then``, before the arm moves; the gripper, checked empty, opens
meanwhile); it then moves to the approach pose (joint space),
descends in a straight line, grasps and verifies, and departs in a straight line. A drop-off
applies the same relative poses to the desired object pose.

A task that fails or is cancelled with the gripper near the object leaves the arm clear of it
where it can: a grab that has not lifted the object yet releases it, and the gripper backs off
straight along its own z; the result says what the gripper holds and what to do next. The
waiting pose backs off first too when the arm starts in contact with something.
"""

from __future__ import annotations

import bisect
import itertools
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import msgspec

from objectgrabber.bus.action import GoalHandle
from schemas.cart_move import PLAN_CHAIN, CartMoveGoal, CartMoveResult
from schemas.codes import ActionCode, CartCommand, GrabberReturn, GripperCommand, QueryCode
from schemas.geometry import PoseStamped
from schemas.gripper import GripperReply
from schemas.object_grabber import (
    MAX_SPEED_FACTOR,
    MIN_SPEED_FACTOR,
    ObjectGrabberFeedback,
    ObjectGrabberGoal,
    ObjectGrabberResult,
)
from schemas.viewer import GoalKeyPoses
from services.object_grabber.errors import Cancelled, GrabberFailure
from services.object_grabber.keyposes import KeyPoses, backed_off, key_poses
from services.object_grabber.layers import Layers
from services.object_grabber.progress import STAGES, WAITING_POSE_AFTER_BACK_OFF, Stage

log = logging.getLogger(__name__)

#: Failure codes by the motion that failed, and how deep into a plan each is.
_PLAN_FAILURES = (
    GrabberReturn.FAILED_CANNOT_APPROACH,
    GrabberReturn.FAILED_CANNOT_REACH_GRASP_POSE,
    GrabberReturn.FAILED_CANNOT_REACH_DEPART_POSE,
)

#: How far the gripper backs off along its own z (away from the object) [m].
BACK_OFF = 0.1
#: A failed task backs off only when the gripper is this near its grasp or place pose [m]
#: (touching the object or nearly; the approach and depart poses are 0.1 m away).
NEAR_OBJECT = 0.05

#: The manip_query questions of one strategy's poses, in the order of a task's motions.
_POSE_QUERIES = (
    QueryCode.GET_APPROACH_POSE_TRANSFORMS,
    QueryCode.GET_GRASP_POSE_TRANSFORMS,
    QueryCode.GET_DEPART_POSE_TRANSFORMS,
)


@dataclass(frozen=True)
class Motion:
    """A planned motion to execute, its feedback stage and its failure code."""

    plan: CartMoveResult
    stage: Stage
    failure: GrabberReturn


@dataclass(frozen=True)
class Recovery:
    """What a failure of the running task must undo: the gripper pose at the object, and
    whether the object is to be let go (a grab that has not lifted it yet)."""

    target: PoseStamped
    release: bool


@dataclass
class PlannedTask:
    """Three planned motions (approach, grasp/place, depart) for one option."""

    strategy: int
    option: int
    poses: KeyPoses
    plans: list[CartMoveResult] = field(default_factory=list)

    @property
    def duration(self) -> float:
        """The planned motion time [s]."""
        return sum(p.computed_arrival_time for p in self.plans)


class Grabber:
    """Runs object_grabber goals against the layers below."""

    def __init__(
        self, layers: Layers, publish_key_poses: Callable[[GoalKeyPoses], None] | None = None
    ) -> None:
        self.layers = layers
        self._publish_key_poses = publish_key_poses
        self.speed_factor = 1.0
        self.last_choice: tuple[int, int] | None = None
        self._recovery: Recovery | None = None

    # ---- entry point ---------------------------------------------------------------------
    def run(self, handle: GoalHandle[ObjectGrabberGoal]) -> ObjectGrabberResult:
        """Run one goal; every failure becomes a result with the grabber's own code."""
        goal = handle.goal
        self._recovery = None
        try:
            return self._dispatch(handle, goal)
        except GrabberFailure as exc:  # Cancelled too
            log.info("goal %s failed: %s", handle.goal_id, exc)
            recovery, self._recovery = self._recovery, None
            if recovery is None and not isinstance(exc, Cancelled):
                return ObjectGrabberResult(exc.code, exc.message)
            return ObjectGrabberResult(exc.code, f"{exc.message}; {self._recover(recovery)}")
        finally:
            self._recovery = None

    def _dispatch(
        self, handle: GoalHandle[ObjectGrabberGoal], goal: ObjectGrabberGoal
    ) -> ObjectGrabberResult:
        try:
            code = ActionCode(goal.action_code)
        except ValueError:
            known = ", ".join(f"{c.value} {c.name}" for c in ActionCode)
            raise GrabberFailure(
                GrabberReturn.ACTION_CODE_UNKNOWN,
                f"unknown action_code {goal.action_code}; known: {known}",
            ) from None
        if code == ActionCode.TEST_CODE:
            return ObjectGrabberResult(
                GrabberReturn.SUCCESS, f"object grabber ready (gripper {self.layers.gripper_id})"
            )
        if code == ActionCode.SET_SPEED_FACTOR:
            self.speed_factor = goal.speed_factor
            return ObjectGrabberResult(
                GrabberReturn.SUCCESS, f"speed factor set to {goal.speed_factor}"
            )
        if code == ActionCode.MOVE_TO_WAITING_POSE:
            return self._waiting_pose(handle, goal)
        if code == ActionCode.CART_MOVE_CURRENT_TO_CART_GOAL:
            return self._cart_goal(handle, goal)
        if code == ActionCode.GRAB_OBJECT:
            return self._grab(handle, goal)
        if code == ActionCode.DROPOFF_OBJECT:
            return self._dropoff(handle, goal)
        return self._straddle(handle, goal)

    # ---- helpers -------------------------------------------------------------------------
    def _speed(self, goal: ObjectGrabberGoal) -> float:
        """The speed factor of the goal's motions: the goal's times the setting."""
        f = self.speed_factor * goal.speed_factor
        if not MIN_SPEED_FACTOR <= f <= MAX_SPEED_FACTOR:
            raise GrabberFailure(
                GrabberReturn.SPEED_FACTOR_OUT_OF_RANGE,
                f"speed_factor {goal.speed_factor:g} times the set speed factor "
                f"{self.speed_factor:g} is {f:g}; the product must be within "
                f"[{MIN_SPEED_FACTOR:g}, {MAX_SPEED_FACTOR:g}]",
            )
        return f

    def _feedback(
        self, handle: GoalHandle[ObjectGrabberGoal], stage: Stage, message: str = ""
    ) -> None:
        """Enter ``stage`` (its start progress), unless the goal was cancelled."""
        if handle.cancel_requested:
            raise Cancelled(f"cancelled before {stage.name}")
        handle.publish_feedback(ObjectGrabberFeedback(stage.name, stage.at(0.0), message))

    def _holding(self) -> bool | None:
        """Whether the gripper holds an object (TEST_GRASP); None when it cannot tell."""
        try:
            return self.layers.gripper(GripperCommand.TEST_GRASP).holding
        except GrabberFailure as exc:
            log.warning("after a failure: %s", exc.message)
            return None

    # ---- recovery ------------------------------------------------------------------------
    def _recover(self, recovery: Recovery | None) -> str:
        """After a failed or cancelled task: near the object, let go of it if the task says so
        and back off; then say what the gripper holds and what to do next."""
        held = self._holding()
        steps: list[str] = []
        if recovery is not None and self._near(recovery.target):
            if recovery.release and held is not False:
                released = self._release_quietly()
                steps.append(released)
                held = self._holding()
            steps.append(self._back_off_now())
        if held is None:
            steps.append(
                "gripper state unknown: ask it (TEST_GRASP) when it is back; "
                "if it holds the object, DROPOFF_OBJECT puts it down"
            )
        elif held:
            steps.append("gripper holding an object: DROPOFF_OBJECT puts it down")
        else:
            steps.append("gripper holding nothing")
        return "; ".join(steps)

    def _release_quietly(self) -> str:
        try:
            reply = self.layers.gripper(GripperCommand.RELEASE)
        except GrabberFailure as exc:
            return f"could not release ({exc.message})"
        return "released" if reply.success else f"could not release ({reply.message})"

    def _near(self, target: PoseStamped) -> bool:
        """Whether the gripper is within :data:`NEAR_OBJECT` of ``target`` (False if unknown)."""
        try:
            here = self.layers.cart(
                CartMoveGoal(CartCommand.GET_TOOL_POSE, des_pose_gripper=target)
            )
        except GrabberFailure:
            return False
        if not self.layers.cart_ok(here) or here.current_pose_gripper is None:
            return False
        a, b = here.current_pose_gripper.pose.position, target.pose.position
        return math.dist(a.as_list(), b.as_list()) < NEAR_OBJECT

    def _back_off_now(self) -> str:
        """Back off (plan and execute, not cancellable: it is the way out); what happened."""
        try:
            plan = self._back_off_plan(self.speed_factor)
            result = self.layers.execute(plan.plan_id, threading.Event())
        except GrabberFailure as exc:
            return (
                f"could not back off ({exc.message}): MOVE_TO_WAITING_POSE once cart_move answers"
            )
        if not self.layers.cart_ok(result):
            return f"could not back off ({result.message}): MOVE_TO_WAITING_POSE next"
        return f"backed off {BACK_OFF:g} m"

    def _back_off_plan(self, speed: float) -> CartMoveResult:
        """A straight line :data:`BACK_OFF` back along the gripper's z from where it is (a line
        may start in contact with what the gripper touches or holds)."""
        here = self.layers.cart(CartMoveGoal(CartCommand.GET_TOOL_POSE))
        if not self.layers.cart_ok(here) or here.current_pose_gripper is None:
            raise GrabberFailure(GrabberReturn.FAILED_CANNOT_REACH, here.message)
        plan = self.layers.cart(
            CartMoveGoal(
                CartCommand.PLAN_PATH_CURRENT_TO_GOAL_GRIPPER_POSE,
                des_pose_gripper=backed_off(here.current_pose_gripper, BACK_OFF),
                speed_factor=speed,
            )
        )
        if not self.layers.cart_ok(plan):
            raise GrabberFailure(GrabberReturn.FAILED_CANNOT_REACH, plan.message)
        return plan

    def _object_pose(self, goal: ObjectGrabberGoal) -> PoseStamped:
        if goal.object_frame is None:
            raise GrabberFailure(
                GrabberReturn.FAILED_CANNOT_REACH, "this action needs object_frame (a PoseStamped)"
            )
        return goal.object_frame

    def _execute(
        self,
        handle: GoalHandle[ObjectGrabberGoal],
        plan: CartMoveResult,
        stage: Stage,
        failure: GrabberReturn,
    ) -> float:
        """Execute one planned motion, reporting its progress through ``stage``."""
        return self._execute_chain(handle, [Motion(plan, stage, failure)])

    def _execute_chain(self, handle: GoalHandle[ObjectGrabberGoal], motions: list[Motion]) -> float:
        """Execute planned motions back to back as one trajectory (cart_move runs the chain
        ``"a+b"`` without a hand-off between them), reporting each one's stage and progress; a
        failure gets the code of the motion that was running."""
        durations = [m.plan.computed_arrival_time for m in motions]
        total = sum(durations)
        ends = list(itertools.accumulate(durations))
        running = [0]

        def announce(k: int) -> None:
            m = motions[k]
            self._feedback(handle, m.stage, f"{durations[k]:.2f} s planned")

        def on_feedback(fb: object) -> None:
            elapsed = float(getattr(fb, "progress", 0.0)) * total
            k = min(bisect.bisect_left(ends, elapsed), len(motions) - 1)
            while running[0] < k:
                running[0] += 1
                announce(running[0])
            m = motions[k]
            begin = ends[k] - durations[k]
            local = (elapsed - begin) / durations[k] if durations[k] > 0 else 1.0
            handle.publish_feedback(ObjectGrabberFeedback(m.stage.name, m.stage.at(local)))

        announce(0)
        plan_id = PLAN_CHAIN.join(m.plan.plan_id for m in motions)
        result = self.layers.execute(plan_id, handle.cancel_event, on_feedback)
        if not self.layers.cart_ok(result):
            failed = motions[running[0]]
            raise GrabberFailure(failed.failure, f"{failed.stage.name}: {result.message}")
        return total

    def _gripper(self, cmd: GripperCommand) -> GripperReply:
        return self._gripper_soon(cmd)()

    def _gripper_soon(self, cmd: GripperCommand) -> Callable[[], GripperReply]:
        """Send a gripper command now; the returned function waits for and logs its reply."""
        pending = self.layers.gripper_soon(cmd)

        def reply() -> GripperReply:
            answer = pending()
            self._log_gripper(cmd, answer)
            return answer

        return reply

    def _log_gripper(self, cmd: GripperCommand, reply: GripperReply) -> None:
        log.info(
            "gripper %s: success=%s holding=%s (%s)",
            cmd.name,
            reply.success,
            reply.holding,
            reply.message,
        )

    def _settle(self, pending: Callable[[], GripperReply], failure: GrabberFailure) -> None:
        """Wait for a gripper command sent before ``failure`` so that the gripper is at rest
        when the failure is reported; a gripper error is added to the failure's message."""
        try:
            pending()
        except GrabberFailure as gripper:
            message = f"{failure.message}; gripper: {gripper.message}"
            raise GrabberFailure(failure.code, message) from gripper

    def _announce(
        self, handle: GoalHandle[ObjectGrabberGoal], goal: ObjectGrabberGoal, task: PlannedTask
    ) -> None:
        """Publish the chosen key poses (for viewers); nothing is published without a sink."""
        if self._publish_key_poses is None or goal.object_frame is None:
            return
        self._publish_key_poses(
            GoalKeyPoses(
                handle.goal_id,
                goal.action_code,
                goal.object_id,
                goal.object_frame,
                task.poses.approach,
                task.poses.grasp,
                task.poses.depart,
            )
        )

    # ---- planning ------------------------------------------------------------------------
    def _options(
        self, object_id: int, preferred: int, first: tuple[int, int] | None = None
    ) -> list[tuple[int, int, list]]:
        """(strategy, option index, [approach, grasp, depart] relative poses), preferred first.

        The preferred strategy's poses are asked together with the list of strategies (one
        round trip when it is available, as it most often is)."""
        listed = self.layers.manip_soon(object_id, [QueryCode.GRASP_STRATEGY_OPTIONS_QUERY])
        preferred_poses = self.layers.manip_soon(object_id, _POSE_QUERIES, preferred)
        reply = listed()[0]
        strategies = list(reply.grasp_strategy_options)
        if not reply.valid_reply or not strategies:
            raise GrabberFailure(
                GrabberReturn.NO_KNOWN_GRASP_OPTIONS_THIS_GRIPPER_AND_OBJECT,
                f"no grasp strategy for object {object_id} with gripper {self.layers.gripper_id}",
            )
        if preferred in strategies:
            strategies.remove(preferred)
            strategies.insert(0, preferred)
        options = []
        for strategy in strategies:
            replies = (
                preferred_poses()
                if strategy == preferred
                else self.layers.manip_all(object_id, _POSE_QUERIES, strategy)
            )
            poses = [reply.gripper_pose_options for reply in replies]
            for i in range(min(len(p) for p in poses)):
                options.append((strategy, i, [p[i] for p in poses]))
        if first is not None:
            options.sort(key=lambda o: (o[0], o[1]) != first)
        return options

    def _plan(self, object_pose: PoseStamped, options: list, speed: float) -> PlannedTask:
        """The first option whose three motions all plan; nothing moves."""
        started = time.monotonic()
        deepest = -1
        reasons: list[str] = []
        for strategy, index, (approach, grasp, depart) in options:
            task = PlannedTask(strategy, index, key_poses(object_pose, approach, grasp, depart))
            steps = (
                (CartCommand.PLAN_JSPACE_PATH_CURRENT_TO_CART_GRIPPER_POSE, task.poses.approach),
                (CartCommand.PLAN_PATH_CURRENT_TO_GOAL_GRIPPER_POSE, task.poses.grasp),
                (CartCommand.PLAN_PATH_CURRENT_TO_GOAL_GRIPPER_POSE, task.poses.depart),
            )
            goals = [
                CartMoveGoal(
                    command,
                    des_pose_gripper=pose,
                    speed_factor=speed,
                    object_pose=object_pose,  # only that object may touch the gripper
                )
                for command, pose in steps
            ]
            # one request: the motions planned one from the other's end against one scene
            result = self.layers.cart(msgspec.structs.replace(goals[0], then=goals[1:]))
            if not self.layers.cart_ok(result):
                depth = min(len(result.plans), len(steps) - 1)
                deepest = max(deepest, depth)
                reasons.append(
                    f"strategy {strategy} option {index}: "
                    f"{_PLAN_FAILURES[depth].name}: {result.message}"
                )
                continue
            task.plans = list(result.plans)
            log.info(
                "planned strategy %d option %d in %.1f ms%s",
                strategy,
                index,
                (time.monotonic() - started) * 1000,
                f" (refused first: {' | '.join(reasons)})" if reasons else "",
            )
            return task
        code = GrabberReturn.FAILED_CANNOT_REACH if deepest <= 0 else _PLAN_FAILURES[deepest]
        raise GrabberFailure(code, "no option could be planned; " + " | ".join(reasons[:6]))

    # ---- tasks ---------------------------------------------------------------------------
    def _grab(
        self, handle: GoalHandle[ObjectGrabberGoal], goal: ObjectGrabberGoal
    ) -> ObjectGrabberResult:
        stage = STAGES[ActionCode.GRAB_OBJECT]
        object_pose = self._object_pose(goal)
        self._feedback(handle, stage["plan"])
        held = self.layers.gripper_soon(GripperCommand.TEST_GRASP)
        options = self._options(goal.object_id, goal.grasp_option)
        if held().holding:
            raise GrabberFailure(
                GrabberReturn.GRIPPER_FAILURE,
                "the gripper already holds an object: drop it off (DROPOFF_OBJECT) first",
            )
        opening = self._gripper_soon(GripperCommand.RELEASE)  # holds nothing: opens as we plan
        try:
            task = self._plan(object_pose, options, self._speed(goal))
        except GrabberFailure as failure:
            self._settle(opening, failure)
            raise
        self._announce(handle, goal, task)
        approach, grasp, depart = task.plans
        self._feedback(handle, stage["open"])
        opened = opening()
        if not opened.success:
            raise GrabberFailure(
                GrabberReturn.GRIPPER_FAILURE, f"could not open the gripper: {opened.message}"
            )
        self._recovery = Recovery(task.poses.grasp, release=True)
        moved = self._execute_chain(
            handle,
            [
                Motion(approach, stage["approach"], GrabberReturn.FAILED_CANNOT_APPROACH),
                Motion(grasp, stage["descend"], GrabberReturn.FAILED_CANNOT_REACH_GRASP_POSE),
            ],
        )
        self._feedback(handle, stage["grasp"])
        grasped = self._gripper(GripperCommand.GRASP)  # its reply says whether it holds
        self._feedback(handle, stage["verify"])
        if not grasped.holding:
            self._recovery = Recovery(task.poses.grasp, release=False)
            self._gripper(GripperCommand.RELEASE)
            self._execute(
                handle, depart, stage["back off"], GrabberReturn.FAILED_CANNOT_REACH_DEPART_POSE
            )
            self._recovery = None  # backed off already
            raise GrabberFailure(
                GrabberReturn.FAILED_OBJECT_NOT_IN_GRIPPER,
                f"nothing held after GRASP at the pick-up pose of object "
                f"{goal.object_id}; released and backed off",
            )
        self.last_choice = (task.strategy, task.option)
        self._recovery = Recovery(task.poses.grasp, release=False)
        moved += self._execute(
            handle, depart, stage["depart"], GrabberReturn.FAILED_CANNOT_REACH_DEPART_POSE
        )
        if not self.layers.gripper(GripperCommand.TEST_GRASP).holding:
            raise GrabberFailure(
                GrabberReturn.FAILED_OBJECT_NOT_IN_GRIPPER, "the object was lost during the depart"
            )
        self._feedback(handle, stage["done"])
        return ObjectGrabberResult(
            GrabberReturn.SUCCESS,
            f"grabbed object {goal.object_id} (strategy {task.strategy}, option {task.option})",
            moved,
        )

    def _dropoff(
        self, handle: GoalHandle[ObjectGrabberGoal], goal: ObjectGrabberGoal
    ) -> ObjectGrabberResult:
        stage = STAGES[ActionCode.DROPOFF_OBJECT]
        object_pose = self._object_pose(goal)
        self._feedback(handle, stage["verify"])
        held = self.layers.gripper_soon(GripperCommand.TEST_GRASP)
        options = self._options(goal.object_id, goal.grasp_option, self.last_choice)
        if not held().holding:
            raise GrabberFailure(
                GrabberReturn.FAILED_OBJECT_NOT_IN_GRIPPER,
                "nothing is held: there is nothing to drop off",
            )
        self._feedback(handle, stage["plan"])
        task = self._plan(object_pose, options, self._speed(goal))
        self._announce(handle, goal, task)
        approach, place, depart = task.plans
        self._recovery = Recovery(task.poses.grasp, release=False)
        moved = self._execute_chain(
            handle,
            [
                Motion(approach, stage["approach"], GrabberReturn.FAILED_CANNOT_APPROACH),
                Motion(place, stage["place"], GrabberReturn.FAILED_CANNOT_REACH_DESIRED_POSE),
            ],
        )
        self._feedback(handle, stage["release"])
        released = self._gripper(GripperCommand.RELEASE)
        if not released.success:
            raise GrabberFailure(
                GrabberReturn.GRIPPER_FAILURE, f"the gripper did not let go: {released.message}"
            )
        moved += self._execute(
            handle, depart, stage["depart"], GrabberReturn.FAILED_CANNOT_REACH_DEPART_POSE
        )
        if self.layers.gripper(GripperCommand.TEST_GRASP).holding:
            raise GrabberFailure(GrabberReturn.GRIPPER_FAILURE, "still holding after the release")
        self.last_choice = None
        self._feedback(handle, stage["done"])
        return ObjectGrabberResult(
            GrabberReturn.SUCCESS, f"dropped off object {goal.object_id}", moved
        )

    def _straddle(
        self, handle: GoalHandle[ObjectGrabberGoal], goal: ObjectGrabberGoal
    ) -> ObjectGrabberResult:
        stage = STAGES[ActionCode.STRADDLE_OBJECT]
        object_pose = self._object_pose(goal)
        self._feedback(handle, stage["plan"])
        held = self.layers.gripper_soon(GripperCommand.TEST_GRASP)
        options = self._options(goal.object_id, goal.grasp_option)
        if held().holding:
            raise GrabberFailure(
                GrabberReturn.GRIPPER_FAILURE,
                "the gripper holds an object: STRADDLE_OBJECT opens the gripper and would drop "
                "it; DROPOFF_OBJECT first",
            )
        task = self._plan(object_pose, options, self._speed(goal))
        self._announce(handle, goal, task)
        self._feedback(handle, stage["open"])
        opened = self._gripper(GripperCommand.RELEASE)
        if not opened.success:
            raise GrabberFailure(
                GrabberReturn.GRIPPER_FAILURE, f"could not open the gripper: {opened.message}"
            )
        approach, descend = task.plans[0], task.plans[1]
        self._recovery = Recovery(task.poses.grasp, release=False)
        moved = self._execute_chain(
            handle,
            [
                Motion(approach, stage["approach"], GrabberReturn.FAILED_CANNOT_APPROACH),
                Motion(descend, stage["descend"], GrabberReturn.FAILED_CANNOT_REACH_GRASP_POSE),
            ],
        )
        return ObjectGrabberResult(
            GrabberReturn.SUCCESS, f"straddling object {goal.object_id}", moved
        )

    def _waiting_pose(
        self, handle: GoalHandle[ObjectGrabberGoal], goal: ObjectGrabberGoal
    ) -> ObjectGrabberResult:
        stage = STAGES[ActionCode.MOVE_TO_WAITING_POSE]
        self._feedback(handle, stage["plan"])
        speed = self._speed(goal)
        direct = self.layers.cart(
            CartMoveGoal(CartCommand.PLAN_PATH_CURRENT_TO_WAITING_POSE, speed_factor=speed)
        )
        if self.layers.cart_ok(direct):
            moved = self._execute(
                handle, direct, stage["waiting_pose"], GrabberReturn.FAILED_CANNOT_REACH
            )
            return ObjectGrabberResult(GrabberReturn.SUCCESS, "at the waiting pose", moved)
        # refused from here (e.g. the gripper in contact with an object): back off first
        try:
            back = self._back_off_plan(speed)
        except GrabberFailure as exc:
            raise GrabberFailure(
                GrabberReturn.FAILED_CANNOT_REACH,
                f"{direct.message}; backing off first fails too: {exc.message}",
            ) from exc
        plan = self.layers.cart(
            CartMoveGoal(
                CartCommand.PLAN_PATH_CURRENT_TO_WAITING_POSE,
                q_start=back.q_arm,
                speed_factor=speed,
            )
        )
        if not self.layers.cart_ok(plan):
            raise GrabberFailure(
                GrabberReturn.FAILED_CANNOT_REACH,
                f"{direct.message}; after backing off {BACK_OFF:g} m: {plan.message}",
            )
        moved = self._execute_chain(
            handle,
            [
                Motion(back, stage["back_off"], GrabberReturn.FAILED_CANNOT_REACH),
                Motion(plan, WAITING_POSE_AFTER_BACK_OFF, GrabberReturn.FAILED_CANNOT_REACH),
            ],
        )
        return ObjectGrabberResult(
            GrabberReturn.SUCCESS, f"at the waiting pose (backed off {BACK_OFF:g} m first)", moved
        )

    def _cart_goal(
        self, handle: GoalHandle[ObjectGrabberGoal], goal: ObjectGrabberGoal
    ) -> ObjectGrabberResult:
        stage = STAGES[ActionCode.CART_MOVE_CURRENT_TO_CART_GOAL]
        pose = self._object_pose(goal)
        self._feedback(handle, stage["plan"])
        plan = self.layers.cart(
            CartMoveGoal(
                CartCommand.PLAN_JSPACE_PATH_CURRENT_TO_CART_GRIPPER_POSE,
                des_pose_gripper=pose,
                speed_factor=self._speed(goal),
            )
        )
        if not self.layers.cart_ok(plan):
            raise GrabberFailure(GrabberReturn.FAILED_CANNOT_REACH_DESIRED_POSE, plan.message)
        moved = self._execute(
            handle, plan, stage["move"], GrabberReturn.FAILED_CANNOT_REACH_DESIRED_POSE
        )
        return ObjectGrabberResult(GrabberReturn.SUCCESS, "at the desired gripper pose", moved)

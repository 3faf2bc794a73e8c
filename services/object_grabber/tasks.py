"""The object grabber's tasks: GRAB, DROPOFF, STRADDLE, waiting pose, Cartesian goal, speed.

A grab tries grasp strategies × pose options in preference order and takes the first whose
approach, grasp and depart motions are all planned (from ``q_start``, before the arm moves; the
gripper, checked empty, opens meanwhile); it then moves to the approach pose (joint space),
descends in a straight line, grasps and verifies, and departs in a straight line. A drop-off
applies the same relative poses to the desired object pose.
"""

from __future__ import annotations

import bisect
import itertools
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from objectgrabber.bus.action import GoalHandle
from schemas.cart_move import PLAN_CHAIN, CartMoveGoal, CartMoveResult
from schemas.codes import ActionCode, CartCommand, GrabberReturn, GripperCommand, QueryCode
from schemas.geometry import PoseStamped
from schemas.gripper import GripperReply
from schemas.object_grabber import ObjectGrabberFeedback, ObjectGrabberGoal, ObjectGrabberResult
from schemas.viewer import GoalKeyPoses
from services.object_grabber.errors import Cancelled, GrabberFailure
from services.object_grabber.keyposes import KeyPoses, key_poses
from services.object_grabber.layers import Layers

log = logging.getLogger(__name__)

#: Failure codes by the motion that failed, and how deep into a plan each is.
_PLAN_FAILURES = (
    GrabberReturn.FAILED_CANNOT_APPROACH,
    GrabberReturn.FAILED_CANNOT_REACH_GRASP_POSE,
    GrabberReturn.FAILED_CANNOT_REACH_DEPART_POSE,
)

#: The manip_query questions of one strategy's poses, in the order of a task's motions.
_POSE_QUERIES = (
    int(QueryCode.GET_APPROACH_POSE_TRANSFORMS),
    int(QueryCode.GET_GRASP_POSE_TRANSFORMS),
    int(QueryCode.GET_DEPART_POSE_TRANSFORMS),
)


@dataclass(frozen=True)
class Motion:
    """A planned motion to execute, its feedback stage, progress span and failure code."""

    plan: CartMoveResult
    stage: str
    start: float
    span: float
    failure: GrabberReturn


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

    # ---- entry point ---------------------------------------------------------------------
    def run(self, handle: GoalHandle[ObjectGrabberGoal]) -> ObjectGrabberResult:
        """Run one goal; every failure becomes a result with the grabber's own code."""
        goal = handle.goal
        try:
            return self._dispatch(handle, goal)
        except Cancelled as exc:
            return ObjectGrabberResult(int(exc.code), f"{exc.message}; {self._gripper_state()}")
        except GrabberFailure as exc:
            log.info("goal %s failed: %s", handle.goal_id, exc)
            return ObjectGrabberResult(int(exc.code), exc.message)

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
                0, f"object grabber ready (gripper {self.layers.gripper_id})"
            )
        if code == ActionCode.SET_SPEED_FACTOR:
            self.speed_factor = goal.speed_factor
            return ObjectGrabberResult(0, f"speed factor set to {goal.speed_factor}")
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
        return self.speed_factor * goal.speed_factor

    def _feedback(
        self, handle: GoalHandle[ObjectGrabberGoal], stage: str, progress: float, message: str = ""
    ) -> None:
        if handle.cancel_requested:
            raise Cancelled(f"cancelled before {stage}")
        handle.publish_feedback(ObjectGrabberFeedback(stage, round(progress, 4), message))

    def _gripper_state(self) -> str:
        try:
            reply = self.layers.gripper(int(GripperCommand.TEST_GRASP))
        except GrabberFailure as exc:
            return f"gripper state unknown ({exc.message})"
        return "gripper holding an object" if reply.holding else "gripper holding nothing"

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
        stage: str,
        start: float,
        span: float,
        failure: GrabberReturn,
    ) -> float:
        """Execute one planned motion, reporting progress from ``start`` over ``span``."""
        return self._execute_chain(handle, [Motion(plan, stage, start, span, failure)])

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
            self._feedback(handle, m.stage, m.start, f"{durations[k]:.2f} s planned")

        def on_feedback(fb: object) -> None:
            elapsed = float(getattr(fb, "progress", 0.0)) * total
            k = min(bisect.bisect_left(ends, elapsed), len(motions) - 1)
            while running[0] < k:
                running[0] += 1
                announce(running[0])
            m = motions[k]
            begin = ends[k] - durations[k]
            local = (elapsed - begin) / durations[k] if durations[k] > 0 else 1.0
            handle.publish_feedback(
                ObjectGrabberFeedback(m.stage, round(m.start + m.span * min(local, 1.0), 4))
            )

        announce(0)
        plan_id = PLAN_CHAIN.join(m.plan.plan_id for m in motions)
        result = self.layers.execute(plan_id, handle.cancel_event, on_feedback)
        if not self.layers.cart_ok(result):
            failed = motions[running[0]]
            raise GrabberFailure(failed.failure, f"{failed.stage}: {result.message}")
        return total

    def _gripper(self, cmd: GripperCommand) -> GripperReply:
        return self._gripper_soon(cmd)()

    def _gripper_soon(self, cmd: GripperCommand) -> Callable[[], GripperReply]:
        """Send a gripper command now; the returned function waits for and logs its reply."""
        pending = self.layers.gripper_soon(int(cmd))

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
        listed = self.layers.manip_soon(object_id, [int(QueryCode.GRASP_STRATEGY_OPTIONS_QUERY)])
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
            q_start: list[float] = []
            for depth, (command, pose) in enumerate(steps):
                result = self.layers.cart(
                    CartMoveGoal(
                        int(command),
                        des_pose_gripper=pose,
                        q_start=q_start,
                        speed_factor=speed,
                        object_pose=object_pose,  # only that object may touch the gripper
                    )
                )
                if not self.layers.cart_ok(result):
                    deepest = max(deepest, depth)
                    reasons.append(
                        f"strategy {strategy} option {index}: "
                        f"{_PLAN_FAILURES[depth].name}: {result.message}"
                    )
                    break
                task.plans.append(result)
                q_start = result.q_arm
            else:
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
        object_pose = self._object_pose(goal)
        self._feedback(handle, "plan", 0.0)
        held = self.layers.gripper_soon(int(GripperCommand.TEST_GRASP))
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
        self._feedback(handle, "open", 0.05)
        opened = opening()
        if not opened.success:
            raise GrabberFailure(
                GrabberReturn.GRIPPER_FAILURE, f"could not open the gripper: {opened.message}"
            )
        moved = self._execute_chain(
            handle,
            [
                Motion(approach, "approach", 0.1, 0.4, GrabberReturn.FAILED_CANNOT_APPROACH),
                Motion(grasp, "descend", 0.5, 0.15, GrabberReturn.FAILED_CANNOT_REACH_GRASP_POSE),
            ],
        )
        self._feedback(handle, "grasp", 0.65)
        grasped = self._gripper(GripperCommand.GRASP)  # its reply says whether it holds
        self._feedback(handle, "verify", 0.7)
        if not grasped.holding:
            self._gripper(GripperCommand.RELEASE)
            self._execute(
                handle,
                depart,
                "back off",
                0.75,
                0.25,
                GrabberReturn.FAILED_CANNOT_REACH_DEPART_POSE,
            )
            raise GrabberFailure(
                GrabberReturn.FAILED_OBJECT_NOT_IN_GRIPPER,
                f"nothing held after GRASP at the pick-up pose of object "
                f"{goal.object_id}; released and backed off",
            )
        self.last_choice = (task.strategy, task.option)
        moved += self._execute(
            handle, depart, "depart", 0.75, 0.25, GrabberReturn.FAILED_CANNOT_REACH_DEPART_POSE
        )
        if not self.layers.gripper(int(GripperCommand.TEST_GRASP)).holding:
            raise GrabberFailure(
                GrabberReturn.FAILED_OBJECT_NOT_IN_GRIPPER, "the object was lost during the depart"
            )
        self._feedback(handle, "done", 1.0)
        return ObjectGrabberResult(
            0,
            f"grabbed object {goal.object_id} (strategy {task.strategy}, option {task.option})",
            moved,
        )

    def _dropoff(
        self, handle: GoalHandle[ObjectGrabberGoal], goal: ObjectGrabberGoal
    ) -> ObjectGrabberResult:
        object_pose = self._object_pose(goal)
        self._feedback(handle, "verify", 0.0)
        held = self.layers.gripper_soon(int(GripperCommand.TEST_GRASP))
        options = self._options(goal.object_id, goal.grasp_option, self.last_choice)
        if not held().holding:
            raise GrabberFailure(
                GrabberReturn.FAILED_OBJECT_NOT_IN_GRIPPER,
                "nothing is held: there is nothing to drop off",
            )
        self._feedback(handle, "plan", 0.02)
        task = self._plan(object_pose, options, self._speed(goal))
        self._announce(handle, goal, task)
        approach, place, depart = task.plans
        moved = self._execute_chain(
            handle,
            [
                Motion(approach, "approach", 0.05, 0.45, GrabberReturn.FAILED_CANNOT_APPROACH),
                Motion(place, "place", 0.5, 0.15, GrabberReturn.FAILED_CANNOT_REACH_DESIRED_POSE),
            ],
        )
        self._feedback(handle, "release", 0.65)
        released = self._gripper(GripperCommand.RELEASE)
        if not released.success:
            raise GrabberFailure(
                GrabberReturn.GRIPPER_FAILURE, f"the gripper did not let go: {released.message}"
            )
        moved += self._execute(
            handle, depart, "depart", 0.7, 0.3, GrabberReturn.FAILED_CANNOT_REACH_DEPART_POSE
        )
        if self.layers.gripper(int(GripperCommand.TEST_GRASP)).holding:
            raise GrabberFailure(GrabberReturn.GRIPPER_FAILURE, "still holding after the release")
        self.last_choice = None
        self._feedback(handle, "done", 1.0)
        return ObjectGrabberResult(0, f"dropped off object {goal.object_id}", moved)

    def _straddle(
        self, handle: GoalHandle[ObjectGrabberGoal], goal: ObjectGrabberGoal
    ) -> ObjectGrabberResult:
        object_pose = self._object_pose(goal)
        self._feedback(handle, "plan", 0.0)
        task = self._plan(
            object_pose, self._options(goal.object_id, goal.grasp_option), self._speed(goal)
        )
        self._announce(handle, goal, task)
        self._feedback(handle, "open", 0.05)
        opened = self._gripper(GripperCommand.RELEASE)
        if not opened.success:
            raise GrabberFailure(
                GrabberReturn.GRIPPER_FAILURE, f"could not open the gripper: {opened.message}"
            )
        approach, descend = task.plans[0], task.plans[1]
        moved = self._execute_chain(
            handle,
            [
                Motion(approach, "approach", 0.1, 0.6, GrabberReturn.FAILED_CANNOT_APPROACH),
                Motion(descend, "descend", 0.7, 0.3, GrabberReturn.FAILED_CANNOT_REACH_GRASP_POSE),
            ],
        )
        return ObjectGrabberResult(0, f"straddling object {goal.object_id}", moved)

    def _waiting_pose(
        self, handle: GoalHandle[ObjectGrabberGoal], goal: ObjectGrabberGoal
    ) -> ObjectGrabberResult:
        self._feedback(handle, "plan", 0.0)
        plan = self.layers.cart(
            CartMoveGoal(
                int(CartCommand.PLAN_PATH_CURRENT_TO_WAITING_POSE), speed_factor=self._speed(goal)
            )
        )
        if not self.layers.cart_ok(plan):
            raise GrabberFailure(GrabberReturn.FAILED_CANNOT_REACH, plan.message)
        moved = self._execute(
            handle, plan, "waiting_pose", 0.05, 0.95, GrabberReturn.FAILED_CANNOT_REACH
        )
        return ObjectGrabberResult(0, "at the waiting pose", moved)

    def _cart_goal(
        self, handle: GoalHandle[ObjectGrabberGoal], goal: ObjectGrabberGoal
    ) -> ObjectGrabberResult:
        pose = self._object_pose(goal)
        self._feedback(handle, "plan", 0.0)
        plan = self.layers.cart(
            CartMoveGoal(
                int(CartCommand.PLAN_JSPACE_PATH_CURRENT_TO_CART_GRIPPER_POSE),
                des_pose_gripper=pose,
                speed_factor=self._speed(goal),
            )
        )
        if not self.layers.cart_ok(plan):
            raise GrabberFailure(GrabberReturn.FAILED_CANNOT_REACH_DESIRED_POSE, plan.message)
        moved = self._execute(
            handle, plan, "move", 0.05, 0.95, GrabberReturn.FAILED_CANNOT_REACH_DESIRED_POSE
        )
        return ObjectGrabberResult(0, "at the desired gripper pose", moved)

"""The coordinator's tasks: find, grab, drop off, stack and move, by object ID alone.

MANIP_OBJECT finds the object (object_finder), picks it up and drops it off (object_grabber),
moves the arm out of the camera's view and looks again to report where the object ended. A grab
that fails because the object is not where it was seen (it moved) is tried once more at the pose
seen then. ``stack_on`` puts the object on top of the best-fit object of that ID on the surface.
The coordinator knows no robot and no gripper: object IDs, poses and the catalogue's shapes only.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

from objectgrabber.bus.action import GoalHandle
from objectgrabber.placement import distance_xy, placement_error, stack_pose
from robots.catalogue import Catalogue, ObjectSpec
from schemas.codes import (
    ActionCode,
    FindCode,
    GrabberReturn,
    ManipFeedback,
    ManipReturn,
    ManipTask,
    ObjectId,
    PerceptionSource,
)
from schemas.coordinator import CoordinatorFeedback, CoordinatorGoal, CoordinatorResult
from schemas.geometry import PoseStamped
from schemas.object_finder import FindReply
from schemas.object_grabber import ObjectGrabberFeedback, ObjectGrabberGoal
from services.coordinator.errors import ManipFailure, Misplaced, TaskCancelled
from services.coordinator.layers import CellLayers, GrabberOutcome

log = logging.getLogger(__name__)

#: The frame object_finder reports in, and the one placements are checked in.
REFERENCE_FRAME = "system_ref_frame"

#: Each task's stages and the share of its progress (0–1) each takes, in order.
STAGES: dict[ManipTask, tuple[tuple[str, float], ...]] = {
    ManipTask.GET_PICKUP_POSE: (("find", 1.0),),
    ManipTask.FIND_TABLE_SURFACE: (("find", 1.0),),
    ManipTask.GRAB_OBJECT: (("find", 0.1), ("pickup", 0.9)),
    ManipTask.DROPOFF_OBJECT: (
        ("find", 0.05),
        ("dropoff", 0.75),
        ("prepose", 0.15),
        ("look", 0.05),
    ),
    ManipTask.MANIP_OBJECT: (
        ("find", 0.05),
        ("pickup", 0.45),
        ("dropoff", 0.35),
        ("prepose", 0.1),
        ("look", 0.05),
    ),
    ManipTask.MOVE_TO_PRE_POSE: (("prepose", 1.0),),
    ManipTask.STRADDLE_OBJECT: (("find", 0.1), ("move", 0.9)),
    ManipTask.CART_MOVE_TO_GRIPPER_POSE: (("move", 1.0),),
}

#: object_grabber codes of a grab or drop-off that was refused while planning.
_PLAN_CODES = frozenset(
    {
        GrabberReturn.FAILED_CANNOT_REACH,
        GrabberReturn.FAILED_CANNOT_APPROACH,
        GrabberReturn.FAILED_CANNOT_REACH_GRASP_POSE,
        GrabberReturn.FAILED_CANNOT_REACH_DEPART_POSE,
        GrabberReturn.FAILED_CANNOT_REACH_DESIRED_POSE,
        GrabberReturn.FAILED_OBJECT_UNKNOWN,
        GrabberReturn.NO_KNOWN_GRASP_OPTIONS_THIS_GRIPPER_AND_OBJECT,
    }
)


@dataclass(frozen=True)
class Tolerances:
    """How far a dropped-off object may end from its goal: horizontally [m], in height [m],
    in yaw [rad]; and how far an object must have moved for a failed grab to be retried [m]."""

    position: float = 0.01
    height: float = 0.004
    yaw: float = math.radians(3.0)
    moved: float = 0.005


class Progress:
    """A task's stages laid end to end on 0–1."""

    def __init__(self, stages: Sequence[tuple[str, float]]) -> None:
        self._spans: dict[str, tuple[float, float]] = {}
        start = 0.0
        for name, share in stages:
            self._spans[name] = (start, share)
            start += share

    def at(self, stage: str, fraction: float = 0.0) -> float:
        """The task's progress ``fraction`` (0–1) of the way through ``stage``."""
        start, span = self._spans.get(stage, (0.0, 0.0))
        return round(start + span * min(max(fraction, 0.0), 1.0), 4)


@dataclass
class _Run:
    """One goal being worked on: its handle, progress and what the layers answered."""

    handle: GoalHandle[CoordinatorGoal]
    progress: Progress
    grabber_code: int = -1
    finder_code: int = -1
    object_pose: PoseStamped | None = None

    @property
    def goal(self) -> CoordinatorGoal:
        return self.handle.goal

    def feedback(
        self, status: ManipFeedback, stage: str, fraction: float = 0.0, message: str = ""
    ) -> None:
        """Publish feedback; a cancel requested meanwhile stops the task here."""
        if self.handle.cancel_requested:
            raise TaskCancelled(f"cancelled before {stage}")
        self.handle.publish_feedback(
            CoordinatorFeedback(int(status), stage, self.progress.at(stage, fraction), message)
        )

    def result(self, code: ManipReturn, message: str) -> CoordinatorResult:
        return CoordinatorResult(
            int(code), self.grabber_code, self.finder_code, self.object_pose, message=message
        )


class Coordinator:
    """Runs coordinator goals against object_finder and object_grabber."""

    def __init__(
        self,
        layers: CellLayers,
        objects: Catalogue[ObjectSpec],
        tolerances: Tolerances | None = None,
    ) -> None:
        self.layers = layers
        self.objects = objects
        self.tolerances = tolerances or Tolerances()

    # ---- entry point ---------------------------------------------------------------------
    def run(self, handle: GoalHandle[CoordinatorGoal]) -> CoordinatorResult:
        """Run one goal; every failure becomes a result with the coordinator's own code."""
        goal = handle.goal
        try:
            task = ManipTask(goal.action_code)
        except ValueError:
            known = ", ".join(f"{c.value} {c.name}" for c in ManipTask)
            return CoordinatorResult(
                int(ManipReturn.ABORTED),
                message=f"unknown action_code {goal.action_code}; known: {known}",
            )
        run = _Run(handle, Progress(STAGES[task]))
        try:
            run.feedback(ManipFeedback.RECEIVED_NEW_TASK, STAGES[task][0][0])
            self._check(goal)
            message = self._dispatch(run, task)
        except ManipFailure as exc:
            log.info("goal %s (%s) failed: %s", handle.goal_id, task.name, exc)
            run.grabber_code = exc.grabber_code if exc.grabber_code != -1 else run.grabber_code
            run.finder_code = exc.finder_code if exc.finder_code != -1 else run.finder_code
            run.object_pose = exc.object_pose or run.object_pose
            return run.result(exc.code, exc.message)
        return run.result(ManipReturn.MANIP_SUCCESS, message)

    def _check(self, goal: CoordinatorGoal) -> None:
        """Refuse goals that name unknown sources or objects before anything moves."""
        try:
            PerceptionSource(goal.perception_source)
        except ValueError:
            known = ", ".join(f"{s.value} {s.name}" for s in PerceptionSource)
            raise ManipFailure(
                ManipReturn.ABORTED,
                f"unknown perception_source {goal.perception_source}; known: {known}",
            ) from None
        if goal.stack_on and goal.stack_on not in self.objects:
            raise ManipFailure(
                ManipReturn.FAILED_DROPOFF_PLAN,
                f"stack_on {goal.stack_on} is not in the object catalogue "
                f"(known: {self.objects.known()})",
            )

    def _dispatch(self, run: _Run, task: ManipTask) -> str:
        goal = run.goal
        if task == ManipTask.GET_PICKUP_POSE:
            run.object_pose = self._pickup_pose(run)
            return f"object {goal.object_code} found"
        if task == ManipTask.FIND_TABLE_SURFACE:
            reply = self._find(run, int(ObjectId.TABLE_SURFACE))
            run.object_pose = reply.object_pose
            return reply.message or f"surface at z {reply.surface_ht}"
        if task == ManipTask.GRAB_OBJECT:
            self._grab(run, self._pickup_pose(run))
            return f"grabbed object {goal.object_code}"
        if task == ManipTask.DROPOFF_OBJECT:
            return self._place(run, self._dropoff_pose(run, exclude=None))
        if task == ManipTask.MANIP_OBJECT:
            pickup = self._pickup_pose(run)
            wanted = self._dropoff_pose(run, exclude=pickup)
            self._grab(run, pickup)
            return self._place(run, wanted)
        if task == ManipTask.MOVE_TO_PRE_POSE:
            self._prepose(run, ManipReturn.FAILED_MOVE)
            run.feedback(ManipFeedback.COMPLETED_MOVE, "prepose", 1.0)
            return "at the waiting pose"
        if task == ManipTask.STRADDLE_OBJECT:
            pose = self._pickup_pose(run)
            self._move(run, ActionCode.STRADDLE_OBJECT, pose, goal.object_code)
            return f"straddling object {goal.object_code}"
        if goal.gripper_goal_frame is None:
            raise ManipFailure(
                ManipReturn.FAILED_MOVE, "CART_MOVE_TO_GRIPPER_POSE needs gripper_goal_frame"
            )
        self._move(run, ActionCode.CART_MOVE_CURRENT_TO_CART_GOAL, goal.gripper_goal_frame, 0)
        return "at the gripper goal pose"

    # ---- perception ----------------------------------------------------------------------
    def _find(self, run: _Run, object_id: int, stage: str = "find") -> FindReply:
        """Ask object_finder; anything but a find is FAILED_PERCEPTION."""
        run.feedback(ManipFeedback.PERCEPTION_BUSY, stage)
        reply = self.layers.find(object_id)
        run.finder_code = reply.found_object_code
        if reply.found_object_code == FindCode.OBJECT_CODE_NOT_RECOGNIZED:
            raise ManipFailure(
                ManipReturn.FAILED_PERCEPTION,
                f"object_finder does not recognise object code {object_id}: {reply.message}",
            )
        if reply.found_object_code != FindCode.OBJECT_FOUND or reply.object_pose is None:
            raise ManipFailure(
                ManipReturn.FAILED_PERCEPTION,
                f"object {object_id} not found: {reply.message}",
            )
        return reply

    def _locate(self, run: _Run, object_id: int, stage: str = "find") -> PoseStamped:
        """The best-fit pose of ``object_id``; when it is not seen, clear the camera's view
        (the arm to its waiting pose) and look once more."""
        try:
            reply = self._find(run, object_id, stage)
        except ManipFailure as first:
            if run.finder_code != FindCode.OBJECT_NOT_FOUND:
                raise
            log.info("object %d not seen (%s): clearing the view", object_id, first.message)
            self._prepose(run, ManipReturn.FAILED_PERCEPTION, stage)
            reply = self._find(run, object_id, stage)
        assert reply.object_pose is not None  # _find checked it
        return reply.object_pose

    def _pickup_pose(self, run: _Run) -> PoseStamped:
        """Where the object is: found (PCL_VISION) or as given (BLIND_MANIP)."""
        goal = run.goal
        if goal.perception_source == PerceptionSource.BLIND_MANIP:
            if goal.pickup_frame is None:
                raise ManipFailure(ManipReturn.FAILED_PICKUP_PLAN, "BLIND_MANIP needs pickup_frame")
            return goal.pickup_frame
        pose = self._locate(run, goal.object_code)
        run.object_pose = pose
        return pose

    def _dropoff_pose(self, run: _Run, exclude: PoseStamped | None) -> PoseStamped:
        """Where the object should end: ``dropoff_frame``, or on top of the best-fit object of
        ID ``stack_on`` that is not the one at ``exclude`` (the object to be picked up)."""
        goal = run.goal
        if not goal.stack_on:
            if goal.dropoff_frame is None:
                raise ManipFailure(
                    ManipReturn.FAILED_DROPOFF_PLAN, "a drop-off needs dropoff_frame or stack_on"
                )
            if goal.perception_source == PerceptionSource.PCL_VISION:
                self._check_frame(goal.dropoff_frame, "dropoff_frame")  # checked by a look
            return goal.dropoff_frame
        if goal.dropoff_frame is not None:
            self._check_frame(goal.dropoff_frame, "dropoff_frame")  # x, y, yaw of the stack
        reply = self._find(run, goal.stack_on)
        candidates = [
            found
            for found in reply.objects
            if found.object_id == goal.stack_on
            and (exclude is None or distance_xy(found.object_pose.pose, exclude.pose) > 0.03)
        ]
        if not candidates:
            raise ManipFailure(
                ManipReturn.FAILED_PERCEPTION,
                f"no object {goal.stack_on} to stack on besides the one to be moved "
                f"({len(reply.objects)} seen): {reply.message}",
                finder_code=FindCode.OBJECT_NOT_FOUND,
            )
        below = candidates[0].object_pose
        held = self._spec(goal.object_code)
        dropoff = goal.dropoff_frame.pose if goal.dropoff_frame is not None else None
        return stack_pose(below.pose, self._spec(goal.stack_on), held, dropoff)

    def _check_frame(self, pose: PoseStamped, name: str) -> None:
        if pose.header.frame_id != REFERENCE_FRAME:
            raise ManipFailure(
                ManipReturn.FAILED_DROPOFF_PLAN,
                f"{name} is in {pose.header.frame_id!r}; the coordinator checks placements in "
                f"{REFERENCE_FRAME!r}, where object_finder reports: give it there",
            )

    def _spec(self, object_id: int) -> ObjectSpec:
        try:
            return self.objects[object_id]
        except KeyError:
            raise ManipFailure(
                ManipReturn.FAILED_PERCEPTION,
                f"object {object_id} is not in the object catalogue "
                f"(known: {self.objects.known()})",
            ) from None

    def _place(self, run: _Run, wanted: PoseStamped) -> str:
        """Drop the held object off at ``wanted`` and look; an object seen outside the
        tolerances is picked up where it is seen and placed once more (the fingers may let it
        turn a few degrees on the way), then FAILED_DROPOFF if it is still off."""
        self._dropoff(run, wanted)
        try:
            return self._verify(run, wanted)
        except Misplaced as first:
            assert run.object_pose is not None  # _verify saw it
            log.info("%s: picking it up again and placing it once more", first.message)
            self._grab_at(run, run.object_pose, "look")
            self._dropoff(run, wanted, "look")
            placed = self._verify(run, wanted)
            return f"{placed} (placed a second time: the first drop-off ended {first.report})"

    def _verify(self, run: _Run, wanted: PoseStamped) -> str:
        """Look again after a drop-off (PCL_VISION): FAILED_DROPOFF when the object is not
        within the tolerances of ``wanted``; the pose seen becomes the result's."""
        goal = run.goal
        if goal.perception_source == PerceptionSource.BLIND_MANIP:
            return f"dropped off object {goal.object_code} (not checked: BLIND_MANIP)"
        self._prepose(run, ManipReturn.FAILED_MOVE)
        try:
            reply = self._find(run, goal.object_code, "look")
        except ManipFailure as exc:
            raise ManipFailure(
                ManipReturn.FAILED_DROPOFF, f"not seen after the drop-off: {exc.message}"
            ) from exc
        assert reply.object_pose is not None  # _find checked it
        poses = [f.object_pose for f in reply.objects if f.object_id == goal.object_code]
        seen = min(poses or [reply.object_pose], key=lambda p: distance_xy(p.pose, wanted.pose))
        run.object_pose = seen
        dxy, dz, dyaw = placement_error(seen.pose, wanted.pose, self._spec(goal.object_code))
        report = (
            f"{dxy * 1000:.1f} mm, {dz * 1000:+.1f} mm in height and {math.degrees(dyaw):.1f}° "
            f"from the drop-off pose"
        )
        tol = self.tolerances
        if dxy > tol.position or abs(dz) > tol.height or dyaw > tol.yaw:
            raise Misplaced(
                f"object {goal.object_code} ended {report} (tolerance {tol.position * 1000:.0f} "
                f"mm, {tol.height * 1000:.0f} mm, {math.degrees(tol.yaw):.0f}°)",
                report,
            )
        run.feedback(ManipFeedback.COMPLETED_DROPOFF, "look", 1.0)
        return f"object {goal.object_code} placed {report}"

    # ---- the object grabber --------------------------------------------------------------
    def _grabber(
        self,
        run: _Run,
        goal: ObjectGrabberGoal,
        stage: str,
        planning: ManipFeedback,
        moving: ManipFeedback,
        failure: ManipReturn,
    ) -> GrabberOutcome:
        """Run an object grabber goal as ``stage`` of the task, relaying its feedback."""

        def relay(fb: ObjectGrabberFeedback) -> None:
            status = planning if fb.stage == "plan" else moving
            run.handle.publish_feedback(
                CoordinatorFeedback(
                    int(status), fb.stage, run.progress.at(stage, fb.progress), fb.message
                )
            )

        run.feedback(planning, stage)
        outcome = self.layers.grabber(goal, run.handle.cancel_event, relay, failure)
        run.grabber_code = outcome.result.return_code
        return outcome

    def _grab(self, run: _Run, pose: PoseStamped) -> None:
        """Pick the object up; when that fails and a new look finds it moved, try once more."""
        try:
            self._grab_at(run, pose)
            return
        except TaskCancelled:
            raise
        except ManipFailure as failure:
            if run.goal.perception_source != PerceptionSource.PCL_VISION:
                raise
            retry = self._moved_to(run, pose)
            if retry is None:
                raise
            log.info("grab failed (%s); the object moved: trying again", failure.message)
        self._grab_at(run, retry)

    def _moved_to(self, run: _Run, seen: PoseStamped) -> PoseStamped | None:
        """Where the object is now, if a new look finds it moved from ``seen``; else None."""
        try:
            now = self._locate(run, run.goal.object_code)
        except TaskCancelled:
            raise
        except ManipFailure:
            return None
        moved = distance_xy(now.pose, seen.pose)
        _, dz, dyaw = placement_error(now.pose, seen.pose, self._spec(run.goal.object_code))
        tol = self.tolerances
        if moved <= tol.moved and abs(dz) <= tol.moved and dyaw <= tol.yaw:
            return None
        run.object_pose = now
        return now

    def _grab_at(self, run: _Run, pose: PoseStamped, stage: str = "pickup") -> None:
        goal = run.goal
        outcome = self._grabber(
            run,
            ObjectGrabberGoal(
                int(ActionCode.GRAB_OBJECT),
                goal.object_code,
                pose,
                speed_factor=goal.speed_factor,
            ),
            stage,
            ManipFeedback.PICKUP_PLANNING_BUSY,
            ManipFeedback.PICKUP_MOTION_BUSY,
            ManipReturn.FAILED_PICKUP,
        )
        if not outcome.ok:
            code = _failure_code(outcome, ManipReturn.FAILED_PICKUP_PLAN, ManipReturn.FAILED_PICKUP)
            raise ManipFailure(
                code,
                f"grab: {_grabber_name(outcome)}: {outcome.result.message}",
                grabber_code=outcome.result.return_code,
            )
        run.feedback(ManipFeedback.PICKUP_SUCCESSFUL, stage, 1.0 if stage == "pickup" else 0.0)

    def _dropoff(self, run: _Run, pose: PoseStamped, stage: str = "dropoff") -> None:
        goal = run.goal
        outcome = self._grabber(
            run,
            ObjectGrabberGoal(
                int(ActionCode.DROPOFF_OBJECT),
                goal.object_code,
                pose,
                speed_factor=goal.speed_factor,
            ),
            stage,
            ManipFeedback.DROPOFF_PLANNING_BUSY,
            ManipFeedback.DROPOFF_MOTION_BUSY,
            ManipReturn.FAILED_DROPOFF,
        )
        if not outcome.ok:
            if outcome.result.return_code == GrabberReturn.FAILED_OBJECT_NOT_IN_GRIPPER:
                code = ManipReturn.DROPPED_OBJECT
            else:
                code = _failure_code(
                    outcome, ManipReturn.FAILED_DROPOFF_PLAN, ManipReturn.FAILED_DROPOFF
                )
            raise ManipFailure(
                code,
                f"drop-off: {_grabber_name(outcome)}: {outcome.result.message}",
                grabber_code=outcome.result.return_code,
            )

    def _prepose(self, run: _Run, failure: ManipReturn, stage: str = "prepose") -> None:
        """The arm to its waiting pose (out of the camera's view)."""
        goal = run.goal
        outcome = self._grabber(
            run,
            ObjectGrabberGoal(int(ActionCode.MOVE_TO_WAITING_POSE), speed_factor=goal.speed_factor),
            stage,
            ManipFeedback.PREPOSE_MOVE_BUSY,
            ManipFeedback.PREPOSE_MOVE_BUSY,
            failure,
        )
        if not outcome.ok:
            raise ManipFailure(
                failure,
                f"waiting pose: {_grabber_name(outcome)}: {outcome.result.message}",
                grabber_code=outcome.result.return_code,
            )

    def _move(self, run: _Run, action: ActionCode, pose: PoseStamped, object_id: int) -> None:
        """A pass-through motion (STRADDLE, a Cartesian gripper goal)."""
        goal = run.goal
        outcome = self._grabber(
            run,
            ObjectGrabberGoal(int(action), object_id, pose, speed_factor=goal.speed_factor),
            "move",
            ManipFeedback.MOVE_BUSY,
            ManipFeedback.MOVE_BUSY,
            ManipReturn.FAILED_MOVE,
        )
        if not outcome.ok:
            raise ManipFailure(
                ManipReturn.FAILED_MOVE,
                f"{action.name}: {_grabber_name(outcome)}: {outcome.result.message}",
                grabber_code=outcome.result.return_code,
            )
        run.feedback(ManipFeedback.COMPLETED_MOVE, "move", 1.0)


def _failure_code(
    outcome: GrabberOutcome, planning: ManipReturn, moving: ManipReturn
) -> ManipReturn:
    """``planning`` for a goal refused while it was planned, else ``moving``."""
    code = outcome.result.return_code
    return planning if code in _PLAN_CODES and not outcome.past_planning else moving


def _grabber_name(outcome: GrabberOutcome) -> str:
    try:
        return GrabberReturn(outcome.result.return_code).name
    except ValueError:
        return f"code {outcome.result.return_code}"


__all__ = ["STAGES", "Coordinator", "Progress", "Tolerances"]

"""``grabber task FLEET …``: move, stack and grab objects by their ID through the coordinator.

``grabber task ur10 move TOY_BLOCK_ID --to 0.6 -0.2 90`` finds the block, grabs it, drops it
off at x 0.6 m, y −0.2 m with yaw 90° on the table, looks again and prints where it ended.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from objectgrabber.cli.common import EXIT_ERROR_REPLY, CliExit, emit, session
from objectgrabber.cli.layer_commands import resolve_id
from objectgrabber.sdk import object_pose
from objectgrabber.sdk.coordinator import Coordinator
from objectgrabber.sdk.errors import ManipFailed
from schemas.codes import GrabberReturn, ManipFeedback, ManipReturn, ManipTask
from schemas.coordinator import CoordinatorFeedback, CoordinatorGoal, CoordinatorResult
from schemas.geometry import PoseStamped


class StageLines:
    """Prints a line each time the coordinator's stage changes (to stderr)."""

    def __init__(self) -> None:
        self._last: tuple[int, str] | None = None

    def __call__(self, fb: CoordinatorFeedback) -> None:
        key = (fb.feedback_status, fb.stage)
        if key == self._last:
            return
        self._last = key
        name = _name(ManipFeedback, fb.feedback_status)
        note = f"  {fb.message}" if fb.message else ""
        print(f"  {fb.progress * 100:5.1f} %  {name:<22} {fb.stage}{note}", file=sys.stderr)


def _name(enum: Any, code: int) -> str:
    try:
        return str(enum(code).name)
    except ValueError:
        return f"code {code}"


def described(result: CoordinatorResult) -> dict[str, Any]:
    """The result with each code's name beside it."""
    return {
        "manip_return_code": result.manip_return_code,
        "manip_return": _name(ManipReturn, result.manip_return_code),
        "object_grabber_return_code": result.object_grabber_return_code,
        "object_grabber_return": (
            _name(GrabberReturn, result.object_grabber_return_code)
            if result.object_grabber_return_code >= 0
            else "not called"
        ),
        "object_finder_return_code": result.object_finder_return_code,
        "object_pose": result.object_pose,
        "message": result.message,
    }


def _target(
    cell: Coordinator, object_id: int, values: list[float] | None, z: float | None
) -> PoseStamped | None:
    """A drop-off pose from ``--to X Y YAW_DEG`` (z: given, or the surface the camera sees)."""
    if values is None:
        return None
    x, y, yaw = values[0], values[1], math.radians(values[2])
    if z is not None:
        return object_pose(x, y, z, yaw)
    return cell.on_table(object_id, x, y, yaw)


def cmd_task(args: argparse.Namespace) -> int:
    """Run one coordinator task and print its result."""
    object_id = resolve_id(args.object, "object") if getattr(args, "object", None) else 0
    with session(args) as s:
        cell = Coordinator(s, args.fleet, feedback=None if args.quiet else StageLines())
        try:
            goal = _goal(args, cell, object_id)
            result = cell.send(goal)
        except ManipFailed as failure:
            emit(args, described(failure.result))
            print(f"grabber: {failure}", file=sys.stderr)
            return EXIT_ERROR_REPLY
        except KeyboardInterrupt:
            cell.cancel()
            raise
    emit(args, described(result))
    return 0


def _goal(args: argparse.Namespace, cell: Coordinator, object_id: int) -> CoordinatorGoal:
    speed = args.speed_factor
    if args.task == "pre-pose":
        return CoordinatorGoal(int(ManipTask.MOVE_TO_PRE_POSE), speed_factor=speed)
    if args.task == "grab":
        return CoordinatorGoal(int(ManipTask.GRAB_OBJECT), object_id, speed_factor=speed)
    dropoff: PoseStamped | None = _target(cell, object_id, args.to, args.z)
    if args.task == "drop-off":
        if dropoff is None:
            raise CliExit(2, "drop-off needs --to X Y YAW_DEG")
        return CoordinatorGoal(
            int(ManipTask.DROPOFF_OBJECT), object_id, dropoff_frame=dropoff, speed_factor=speed
        )
    if args.task == "stack":
        on = resolve_id(args.on, "object")
        return CoordinatorGoal(
            int(ManipTask.MANIP_OBJECT),
            object_id,
            dropoff_frame=dropoff,
            stack_on=on,
            speed_factor=speed,
        )
    if dropoff is None:
        raise CliExit(2, "move needs --to X Y YAW_DEG")
    return CoordinatorGoal(
        int(ManipTask.MANIP_OBJECT), object_id, dropoff_frame=dropoff, speed_factor=speed
    )


def add_parsers(sub: Any, common: argparse.ArgumentParser) -> None:
    """Register ``task``."""
    p = sub.add_parser(
        "task",
        help="move, stack or grab objects by ID (the coordinator finds them)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("fleet", help="fleet name, e.g. ur10")
    tsub = p.add_subparsers(dest="task", required=True, metavar="TASK")

    def task(name: str, help_text: str, with_object: bool = True) -> argparse.ArgumentParser:
        t = tsub.add_parser(name, parents=[common], help=help_text)
        if with_object:
            t.add_argument("object", help="object ID or name, e.g. 1000 or TOY_BLOCK_ID")
        t.add_argument("--speed-factor", type=float, default=1.0, help="motion speed scale")
        t.add_argument("--quiet", action="store_true", help="no progress lines")
        t.set_defaults(func=cmd_task)
        return t

    def target(t: argparse.ArgumentParser, required: bool) -> None:
        t.add_argument(
            "--to",
            nargs=3,
            type=float,
            metavar=("X", "Y", "YAW_DEG"),
            required=required,
            help="drop-off x, y [m] in system_ref_frame and yaw [deg]",
        )
        t.add_argument(
            "--z", type=float, help="drop-off z [m] (default: resting on the surface seen)"
        )

    target(task("move", "find the object, grab it, drop it off, look again"), True)
    stack = task("stack", "put the object on top of another one found on the table")
    stack.add_argument("--on", required=True, help="ID or name of the object to stack on")
    target(stack, False)
    task("grab", "find the object and pick it up")
    target(task("drop-off", "put the held object down and look where it ended"), True)
    task("pre-pose", "the arm to its waiting pose", with_object=False)

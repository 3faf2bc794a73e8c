#!/usr/bin/env python3
"""The example client: the original's sequence and numbers, on any fleet.

Move to the waiting pose; grab the toy block (TOY_BLOCK_ID) at (0.5, -0.35, 0.7921) in
system_ref_frame with yaw 2.0011 rad; drop it off at the same position with yaw pi (the numbers
live in :mod:`objectgrabber.example_task`, which says why 0.7921). Nothing here names a robot or
a gripper: the fleet decides.

    python examples/object_grabber_client.py --fleet ur10
    python -m examples.object_grabber_client --fleet baxter --json   # one JSON line per step
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable

from objectgrabber.bus.errors import BusError
from objectgrabber.example_task import PICK, PLACE
from objectgrabber.sdk import ObjectGrabber, TaskFailed, connect
from schemas.codes import ObjectId
from schemas.object_grabber import ObjectGrabberFeedback, ObjectGrabberResult


class Progress:
    """Prints feedback as it comes: a line per stage, then one per 10 % of progress."""

    STEP = 0.1

    def __init__(self) -> None:
        self._stage = ""
        self._shown = 0.0

    def __call__(self, feedback: ObjectGrabberFeedback) -> None:
        new_stage = feedback.stage != self._stage
        if not new_stage and not feedback.message and feedback.progress < self._shown + self.STEP:
            return
        self._stage, self._shown = feedback.stage, feedback.progress
        note = f"  {feedback.message}" if feedback.message else ""
        print(f"    {feedback.stage:<13} {feedback.progress * 100:5.1f} %{note}", flush=True)


def report(args: argparse.Namespace, step: str, result: ObjectGrabberResult, wall: float) -> None:
    """Print one step's outcome, as text or as a JSON line."""
    if args.json:
        line = {
            "step": step,
            "return_code": result.return_code,
            "message": result.message,
            "motion_time": result.computed_move_time,
            "wall_time": wall,
        }
        print(json.dumps(line), flush=True)
    else:
        print(
            f"    ok: {result.message} (motion {result.computed_move_time:.2f} s, "
            f"{wall:.2f} s wall)",
            flush=True,
        )


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--fleet", default="ur10", help="fleet name (default ur10)")
    parser.add_argument("--connect", action="append", help="router endpoint")
    parser.add_argument("--speed-factor", type=float, default=1.0, help="motion speed scale")
    parser.add_argument("--quiet", action="store_true", help="no per-stage progress lines")
    parser.add_argument("--json", action="store_true", help="one JSON line per step")
    args = parser.parse_args()
    try:
        session = connect(args.connect)
    except BusError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
    quiet = args.quiet or args.json
    grabber = ObjectGrabber(session, args.fleet, feedback=None if quiet else Progress())
    f = args.speed_factor
    steps: list[tuple[str, Callable[[], ObjectGrabberResult]]] = [
        ("move to the waiting pose", lambda: grabber.move_to_waiting_pose(f)),
        ("grab the toy block", lambda: grabber.grab(ObjectId.TOY_BLOCK_ID, PICK, speed_factor=f)),
        ("drop it off", lambda: grabber.dropoff(ObjectId.TOY_BLOCK_ID, PLACE, speed_factor=f)),
    ]
    code = 0
    for i, (title, step) in enumerate(steps, 1):
        if not args.json:
            print(f"[{i}/{len(steps)}] {title}", flush=True)
        started = time.monotonic()
        try:
            result = step()
        except TaskFailed as exc:
            if args.json:
                print(
                    json.dumps(
                        {
                            "step": title,
                            "return_code": exc.code,
                            "name": exc.name,
                            "message": exc.message,
                        }
                    ),
                    flush=True,
                )
            print(f"    FAILED: {exc}", file=sys.stderr)
            code = 1
            break
        except BusError as exc:
            print(f"    error: {exc}", file=sys.stderr)
            code = 1
            break
        except KeyboardInterrupt:
            grabber.cancel()
            code = 130
            break
        report(args, title, result, time.monotonic() - started)
    session.close()
    return code


if __name__ == "__main__":
    sys.exit(main())

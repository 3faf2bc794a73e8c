#!/usr/bin/env python3
"""The example client: the original's sequence and numbers, on any fleet.

Move to the waiting pose; grab the toy block (TOY_BLOCK_ID) at (0.5, -0.35, 0.7921) in
system_ref_frame with yaw 2.0011 rad; drop it off at the same position with yaw pi. Nothing here
names a robot or a gripper: the fleet decides.

    python examples/object_grabber_client.py --fleet ur10
"""

from __future__ import annotations

import argparse
import math
import sys
import time

from objectgrabber.bus.errors import BusError
from objectgrabber.sdk import ObjectGrabber, TaskFailed, connect, object_pose
from schemas.codes import ObjectId
from schemas.object_grabber import ObjectGrabberFeedback

PICK = object_pose(0.5, -0.35, 0.7921, yaw=2.0011)
PLACE = object_pose(0.5, -0.35, 0.7921, yaw=math.pi)


def show(feedback: ObjectGrabberFeedback) -> None:
    """Print one feedback line: stage and progress."""
    note = f"  {feedback.message}" if feedback.message else ""
    print(f"    {feedback.stage:<13} {feedback.progress * 100:5.1f} %{note}", flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--fleet", default="ur10", help="fleet name (default ur10)")
    parser.add_argument("--connect", action="append", help="router endpoint")
    parser.add_argument("--speed-factor", type=float, default=1.0, help="motion speed scale")
    parser.add_argument("--quiet", action="store_true", help="no per-stage progress lines")
    args = parser.parse_args()
    try:
        session = connect(args.connect)
    except BusError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
    grabber = ObjectGrabber(session, args.fleet, feedback=None if args.quiet else show)
    steps = [
        ("move to the waiting pose", lambda: grabber.move_to_waiting_pose(args.speed_factor)),
        (
            "grab the toy block",
            lambda: grabber.grab(ObjectId.TOY_BLOCK_ID, PICK, speed_factor=args.speed_factor),
        ),
        (
            "drop it off",
            lambda: grabber.dropoff(ObjectId.TOY_BLOCK_ID, PLACE, speed_factor=args.speed_factor),
        ),
    ]
    code = 0
    try:
        for i, (title, step) in enumerate(steps, 1):
            print(f"[{i}/{len(steps)}] {title}", flush=True)
            t = time.monotonic()
            result = step()
            print(
                f"    ok: {result.message} (motion {result.computed_move_time:.2f} s, "
                f"{time.monotonic() - t:.2f} s wall)",
                flush=True,
            )
    except TaskFailed as exc:
        print(f"    FAILED: {exc}", file=sys.stderr)
        code = 1
    except BusError as exc:
        print(f"    error: {exc}", file=sys.stderr)
        code = 1
    except KeyboardInterrupt:
        grabber.cancel()
        code = 130
    finally:
        session.close()
    return code


if __name__ == "__main__":
    sys.exit(main())

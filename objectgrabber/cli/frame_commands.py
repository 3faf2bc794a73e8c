"""``grabber frames echo FLEET TARGET SOURCE``: the pose of SOURCE in TARGET, as ``ros2 run tf2_ros
tf2_echo TARGET SOURCE`` prints it, once a second (``--rate``) until Ctrl-C or ``--count``."""

from __future__ import annotations

import argparse
import math
import threading
from typing import Any

from objectgrabber.bus import codec
from objectgrabber.bus.service import ServiceClient
from objectgrabber.cli.common import add_fleet_argument, emit, fleet_of, session
from schemas import keys
from schemas.frames import FrameRequest
from schemas.geometry import TransformStamped


def _vector(values: Any, digits: int = 3) -> str:
    return "[" + ", ".join(f"{v:.{digits}f}" for v in values) + "]"


def tf2_echo_lines(t: TransformStamped) -> list[str]:
    """The lines tf2_echo prints for a transform (translation [m], rotation as a quaternion
    and as roll-pitch-yaw [rad] and [deg])."""
    from objectgrabber import transforms as tf  # pinocchio: only for this command

    p, q = t.transform.translation, t.transform.rotation
    angles = tf.rpy(tf.make((p.x, p.y, p.z), (q.x, q.y, q.z, q.w)))
    return [
        f"At time {t.header.stamp:.3f}",
        f"- Translation: {_vector((p.x, p.y, p.z))}",
        f"- Rotation: in Quaternion {_vector((q.x, q.y, q.z, q.w))}",
        f"            in RPY (radian) {_vector(angles)}",
        f"            in RPY (degree) {_vector([math.degrees(a) for a in angles])}",
    ]


def cmd_echo(args: argparse.Namespace) -> int:
    """Print the transform between two frames repeatedly."""
    fleet = fleet_of(args)
    request = FrameRequest(args.target_frame, args.source_frame)
    stop = threading.Event()
    printed = 0
    with session(args) as s:
        client = ServiceClient[TransformStamped](
            s,
            keys.service_key(fleet, keys.FRAMES),
            TransformStamped,
            timeout=args.timeout,
            fmt=codec.WireFormat.MSGPACK,
        )
        try:
            while not stop.is_set():
                reply = client.call(request)
                if args.json:
                    emit(args, reply)
                else:
                    print("\n".join(tf2_echo_lines(reply)), flush=True)
                printed += 1
                if args.count and printed >= args.count:
                    break
                stop.wait(1.0 / args.rate)
        except KeyboardInterrupt:
            pass
    return 0


def add_parsers(sub: Any, common: argparse.ArgumentParser) -> None:
    """Register ``grabber frames``."""
    p = sub.add_parser("frames", help="transforms between frames, as tf2 gives them")
    fsub = p.add_subparsers(dest="frames_command", required=True, metavar="VERB")
    e = fsub.add_parser(
        "echo",
        parents=[common],
        help="print the pose of SOURCE in TARGET (like tf2_echo)",
        description=__doc__,
    )
    add_fleet_argument(e)
    e.add_argument("target_frame", help="e.g. world")
    e.add_argument("source_frame", help="e.g. tool0")
    e.add_argument("-r", "--rate", type=float, default=1.0, help="lookups per second (default 1)")
    e.add_argument("-n", "--count", type=int, default=0, help="stop after N lookups")
    e.set_defaults(func=cmd_echo)

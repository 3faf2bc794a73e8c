"""Bench helper process: a bare Zenoh queryable and a project Service side by side."""

from __future__ import annotations

import sys
import threading

import msgspec
import zenoh

from objectgrabber.bus.action import ActionServer, GoalHandle
from objectgrabber.bus.service import Service
from objectgrabber.bus.session import open_client
from schemas.codes import GrabberReturn
from schemas.frames import FrameRequest
from schemas.geometry import Header, Point, Transform, TransformStamped
from schemas.object_grabber import ObjectGrabberGoal, ObjectGrabberResult

REPLY = TransformStamped(Header("world"), "system_ref_frame", Transform(Point(0.0, 0.0, 0.0)))
JSON_REPLY = msgspec.json.encode(REPLY)
MSGPACK_REPLY = msgspec.msgpack.encode(REPLY)


def main() -> None:
    session = open_client([sys.argv[1]])

    def bare(query: zenoh.Query) -> None:
        enc = str(query.encoding)
        data = MSGPACK_REPLY if enc.startswith("application/msgpack") else JSON_REPLY
        query.reply(query.key_expr, data, encoding=enc or "application/json")

    q = session.declare_queryable("bench/bare", bare)
    svc: Service[FrameRequest] = Service(session, "bench/svc", FrameRequest, lambda req: REPLY)

    def execute(handle: GoalHandle[ObjectGrabberGoal]) -> ObjectGrabberResult:
        return ObjectGrabberResult(GrabberReturn.SUCCESS, "")

    act = ActionServer(
        session,
        "bench/action",
        ObjectGrabberGoal,
        execute,
        lambda m: ObjectGrabberResult(18, m),
        one_at_a_time=True,
    )
    token = session.liveliness().declare_token("bench/ready")
    print("ready", flush=True)
    threading.Event().wait(float(sys.argv[2]) if len(sys.argv) > 2 else 600)
    token.undeclare()
    act.close()
    svc.close()
    q.undeclare()
    session.close()


if __name__ == "__main__":
    main()

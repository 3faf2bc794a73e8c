"""A load client for tests/test_load.py: N manip_query requests as fast as it can, then one line
of JSON on stdout ``{"sent", "answered", "errors", "lost", "seconds", "latencies_ms": [...]}``.

``python tests/reliability_load_client.py ENDPOINT FLEET N seq|burst``: ``seq`` waits for each
reply before the next request (latency); ``burst`` sends all N at once and then collects them.
Every request has a 10 s timeout, so the client always ends.
"""

from __future__ import annotations

import json
import sys
import threading
import time

import zenoh

from objectgrabber.bus import codec
from objectgrabber.bus.errors import BusError
from objectgrabber.bus.service import ServiceClient
from objectgrabber.bus.session import open_client
from schemas.codes import GripperId, ObjectId, QueryCode
from schemas.manip_query import ManipQueryReply, ManipQueryRequest

TIMEOUT = 10.0
QUERIES = (
    QueryCode.GRASP_STRATEGY_OPTIONS_QUERY,
    QueryCode.GET_APPROACH_POSE_TRANSFORMS,
    QueryCode.GET_GRASP_POSE_TRANSFORMS,
    QueryCode.GET_DEPART_POSE_TRANSFORMS,
)


def request(i: int) -> ManipQueryRequest:
    """The i-th request: the questions a grab asks, in turn."""
    return ManipQueryRequest(
        ObjectId.TOY_BLOCK_ID, GripperId.STICKY_FINGERS, int(QUERIES[i % len(QUERIES)])
    )


def sequential(session: zenoh.Session, key: str, n: int) -> dict[str, object]:
    """One request at a time; every reply must be a valid answer."""
    client = ServiceClient[ManipQueryReply](session, key, ManipQueryReply, timeout=TIMEOUT)
    latencies: list[float] = []
    errors: list[str] = []
    for i in range(n):
        start = time.perf_counter()
        try:
            reply = client.call(request(i))
            if not reply.valid_reply:
                errors.append(f"request {i}: not a valid reply")
        except BusError as exc:
            errors.append(f"request {i}: {exc}")
        latencies.append((time.perf_counter() - start) * 1e3)
    return {"answered": n - len(errors), "errors": errors[:5], "lost": 0, "latencies_ms": latencies}


def burst(session: zenoh.Session, key: str, n: int) -> dict[str, object]:
    """Every request at once; then wait until each has its reply or its query ended."""
    lock = threading.Lock()
    finished = threading.Semaphore(0)
    answered: list[float] = []
    errors: list[str] = []

    def query(i: int) -> None:
        start = time.perf_counter()
        got: list[zenoh.Reply] = []

        def on_reply(reply: zenoh.Reply) -> None:
            got.append(reply)

        def on_end() -> None:
            with lock:
                if got and got[0].ok is not None:
                    answered.append((time.perf_counter() - start) * 1e3)
                else:
                    errors.append(f"request {i}: {'error reply' if got else 'no reply'}")
            finished.release()

        session.get(
            key,
            zenoh.handlers.Callback(on_reply, on_end),
            payload=codec.encode(request(i), codec.WireFormat.MSGPACK),
            encoding=codec.MSGPACK,
            timeout=TIMEOUT,
        )

    for i in range(n):
        query(i)
    ended = sum(finished.acquire(timeout=TIMEOUT + 5) for _ in range(n))
    return {
        "answered": len(answered),
        "errors": errors[:5],
        "lost": n - ended,
        "latencies_ms": answered,
    }


def main() -> int:
    """Run the load and print its outcome."""
    endpoint, fleet, count, mode = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
    session = open_client([endpoint])
    try:
        key = f"grabber/{fleet}/manip_query"
        start = time.monotonic()
        outcome = (sequential if mode == "seq" else burst)(session, key, count)
        outcome.update(sent=count, seconds=time.monotonic() - start)
    finally:
        session.close()
    print(json.dumps(outcome))
    return 0


if __name__ == "__main__":
    sys.exit(main())

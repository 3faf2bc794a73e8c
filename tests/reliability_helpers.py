"""Helpers of the reliability tests (faults, load, fuzz): raw queries, reply checks, waits.

Every wait here is bounded; nothing sleeps for a fixed time where a condition can be polled.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import Any

import msgspec
import zenoh

from compose.testing import Fleet
from objectgrabber import example_task

#: The example client's pick-up and drop-off poses (system_ref_frame).
PICK, PLACE = example_task.PICK, example_task.PLACE
#: Where the toy block rests when the world is fresh (world frame) [m].
BLOCK_START = (0.5, -0.35, 0.7925)

JSON = "application/json"
MSGPACK = "application/msgpack"


@dataclass
class RawReply:
    """What one raw query got back: ``kind`` is ``ok``, ``err`` or ``none`` (no reply)."""

    kind: str
    payload: bytes
    encoding: str
    seconds: float


def raw_query(
    session: zenoh.Session,
    key: str,
    payload: bytes | None,
    encoding: str | None,
    timeout: float,
) -> RawReply:
    """Send one query as a hostile client would (any bytes, any encoding); its first reply."""
    kwargs: dict[str, Any] = {"timeout": timeout}
    if payload is not None:
        kwargs["payload"] = payload
    if encoding is not None:
        kwargs["encoding"] = encoding
    start = time.monotonic()
    replies = list(session.get(key, **kwargs))
    took = time.monotonic() - start
    if not replies:
        return RawReply("none", b"", "", took)
    reply = replies[0]
    if reply.ok is not None:
        sample = reply.ok
        return RawReply("ok", sample.payload.to_bytes(), str(sample.encoding), took)
    assert reply.err is not None
    err = reply.err
    return RawReply("err", err.payload.to_bytes(), str(err.encoding), took)


def decode_any(data: bytes, encoding: str) -> Any:
    """Decode a reply payload by its encoding (msgpack or JSON); raises if it is neither."""
    if encoding.split(";", 1)[0] == MSGPACK:
        return msgspec.msgpack.decode(data)
    return msgspec.json.decode(data)


def structured_error(reply: RawReply) -> dict[str, Any]:
    """The ``{"code", "message"}`` of an error reply; AssertionError if it is anything else
    (e.g. Zenoh's own ``Timeout``: the service did not answer in time)."""
    try:
        body = decode_any(reply.payload, reply.encoding)
    except msgspec.DecodeError as exc:
        raise AssertionError(f"unstructured error reply {reply.payload[:200]!r}") from exc
    assert isinstance(body, dict), body
    assert isinstance(body.get("code"), str) and body["code"], body
    assert isinstance(body.get("message"), str), body
    return body


def encode_json(value: Any) -> bytes:
    """JSON as a careless client writes it: NaN and Infinity as bare words, any int size."""
    return json.dumps(value, allow_nan=True).encode()


def encode_msgpack(value: Any) -> bytes | None:
    """msgpack, or None where msgpack cannot carry the value (ints beyond 64 bits)."""
    try:
        return msgspec.msgpack.encode(value)
    except (OverflowError, TypeError):
        return None


def wait_for(predicate: Any, timeout: float, what: str, interval: float = 0.02) -> float:
    """Poll ``predicate()`` until true; the seconds it took. AssertionError naming ``what``."""
    start = time.monotonic()
    while not predicate():
        if time.monotonic() - start > timeout:
            raise AssertionError(f"{what}: not within {timeout:g} s")
        time.sleep(interval)
    return time.monotonic() - start


def wait_all_ready(fleet: Fleet, timeout: float) -> float:
    """Wait until the supervisor reports every service ready; the seconds it took."""
    return wait_for(
        lambda: set(fleet.states().values()) == {"ready"},
        timeout,
        f"fleet {fleet.name} ready (states {fleet.states()})",
    )


def wait_restarted(fleet: Fleet, service: str, old_pid: int, timeout: float) -> float:
    """Wait until ``service`` runs in a new process and is ready; the seconds it took."""
    return wait_for(
        lambda: (
            fleet.pids().get(service) not in (None, old_pid)
            and fleet.states().get(service) == "ready"
        ),
        timeout,
        f"{service} restarted and ready (states {fleet.states()})",
    )

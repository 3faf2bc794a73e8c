"""A typed subscriber: each sample decoded (msgpack or JSON, by its encoding) into one message type.

The counterpart of :class:`objectgrabber.bus.node.Publisher`. The callback runs on Zenoh's
subscriber thread, one sample at a time: keep it short. A sample that does not decode is dropped
and reported to ``on_error`` (default: logged): a publication is nobody's request, so there is
no one to answer with an error.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Generic, TypeVar

import msgspec
import zenoh

from objectgrabber.bus import codec
from objectgrabber.bus.errors import BusTimeoutError

log = logging.getLogger(__name__)

T = TypeVar("T")


class Subscriber(Generic[T]):
    """Subscribe to ``key``, decode every sample into ``message_type``, keep the latest one."""

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        message_type: type[T],
        callback: Callable[[T], None] | None = None,
        on_error: Callable[[str, Exception], None] | None = None,
    ) -> None:
        self.key = key
        self._on_error = on_error
        self._type = message_type
        self._callback = callback
        self._changed = threading.Condition()
        self._latest: T | None = None
        self._count = 0
        #: Samples that did not decode into ``message_type`` (logged and dropped).
        self.dropped = 0
        self._sub = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            message = codec.decode(
                sample.payload.to_bytes(), self._type, codec.format_of(sample.encoding)
            )
        except (msgspec.DecodeError, codec.UnsupportedEncodingError) as exc:
            self.dropped += 1
            if self._on_error is not None:
                self._on_error(str(sample.key_expr), exc)
            else:
                log.warning("%s: dropped a sample that is not a %s: %s", self.key, self._type, exc)
            return
        with self._changed:
            self._latest = message
            self._count += 1
            self._changed.notify_all()
        if self._callback is not None:
            self._callback(message)

    @property
    def latest(self) -> T | None:
        """The latest message, or None before the first."""
        return self._latest

    @property
    def count(self) -> int:
        """How many messages arrived so far."""
        return self._count

    def wait(self, timeout: float, until: Callable[[T], bool] | None = None) -> T:
        """The first message arriving from now on for which ``until`` holds (default: any),
        waiting up to ``timeout`` [s] of wall-clock time; :class:`BusTimeoutError` if none.

        ``until`` sees the latest message each time one arrives; a burst may skip some, so test
        something that stays true (a stamp reached, a state entered)."""
        deadline = time.monotonic() + timeout
        with self._changed:
            seen = self._count
            while True:
                if self._count > seen:
                    seen = self._count
                    assert self._latest is not None
                    if until is None or until(self._latest):
                        return self._latest
                left = deadline - time.monotonic()
                if left <= 0:
                    raise BusTimeoutError(f"no such message on {self.key} within {timeout:g} s")
                self._changed.wait(left)

    def close(self) -> None:
        """Undeclare the subscriber."""
        self._sub.undeclare()


class LatestSubscriber(Generic[T]):
    """Subscribe to ``key`` keeping only the newest sample, in Zenoh (no Python per message);
    :meth:`take` decodes it when asked.

    For a stream read now and then (joint_states at 120 Hz, read by a planner or a frame
    lookup): a per-message callback cost its process 1–2.5 % of a core at rest. A sample that
    does not decode is dropped and counted, and :meth:`take` keeps the previous message."""

    def __init__(self, session: zenoh.Session, key: str, message_type: type[T]) -> None:
        self.key = key
        self._type = message_type
        self._latest: T | None = None
        self._lock = threading.Lock()
        #: Samples that did not decode into ``message_type`` (logged and dropped).
        self.dropped = 0
        self._sub = session.declare_subscriber(key, zenoh.handlers.RingChannel(1))

    def take(self) -> T | None:
        """The newest message (decoded now if it came since the last call), None before the
        first."""
        with self._lock:
            sample = self._sub.try_recv()
            if sample is not None:
                try:
                    self._latest = codec.decode(
                        sample.payload.to_bytes(), self._type, codec.format_of(sample.encoding)
                    )
                except (msgspec.DecodeError, codec.UnsupportedEncodingError) as exc:
                    self.dropped += 1
                    log.warning(
                        "%s: dropped a sample that is not a %s: %s", self.key, self._type, exc
                    )
            return self._latest

    def close(self) -> None:
        """Undeclare the subscriber."""
        self._sub.undeclare()


class RecentSubscriber(Generic[T]):
    """Subscribe to ``key`` keeping the newest ``depth`` samples, in Zenoh (no Python per
    message, as :class:`LatestSubscriber`); :meth:`recent` decodes what came since the last
    call. For a reader that wants the message nearest a time, not only the newest (the joint
    state nearest a depth image's stamp). A sample that does not decode is dropped and
    counted."""

    def __init__(self, session: zenoh.Session, key: str, message_type: type[T], depth: int) -> None:
        self.key = key
        self._type = message_type
        self._recent: deque[T] = deque(maxlen=depth)
        self._lock = threading.Lock()
        #: Samples that did not decode into ``message_type`` (logged and dropped).
        self.dropped = 0
        self._sub = session.declare_subscriber(key, zenoh.handlers.RingChannel(depth))

    def recent(self) -> list[T]:
        """The newest messages (at most ``depth``), oldest first."""
        with self._lock:
            while (sample := self._sub.try_recv()) is not None:
                try:
                    self._recent.append(
                        codec.decode(
                            sample.payload.to_bytes(), self._type, codec.format_of(sample.encoding)
                        )
                    )
                except (msgspec.DecodeError, codec.UnsupportedEncodingError) as exc:
                    self.dropped += 1
                    log.warning(
                        "%s: dropped a sample that is not a %s: %s", self.key, self._type, exc
                    )
            return list(self._recent)

    def close(self) -> None:
        """Undeclare the subscriber."""
        self._sub.undeclare()

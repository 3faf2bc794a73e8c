"""The typed subscriber on a real router: decoding, latest message, bounded waits, bad samples."""

from __future__ import annotations

import threading

import zenoh
from conftest import wait_until

from objectgrabber.bus import codec
from objectgrabber.bus.errors import BusTimeoutError
from objectgrabber.bus.node import Publisher
from objectgrabber.bus.subscriber import LatestSubscriber, Subscriber
from schemas.trajectory import Clock

KEY = "grabber/subtest/clock"


def _ready(pub: Publisher, sub: Subscriber[Clock]) -> None:
    """Publish until the subscription has reached the publisher (Zenoh routes it lazily)."""

    def published_and_seen() -> bool:
        pub.put(Clock(0.0))
        return sub.count > 0

    assert wait_until(published_and_seen, 5.0, interval=0.02)


def test_messages_arrive_decoded_and_waits_are_bounded(session: zenoh.Session) -> None:
    received: list[Clock] = []
    sub = Subscriber(session, KEY, Clock, received.append)
    pub = Publisher(session, KEY)
    try:
        _ready(pub, sub)
        pub.put(Clock(1.5))
        assert wait_until(lambda: sub.latest == Clock(1.5), 5.0, interval=0.01)
        assert all(isinstance(m, Clock) for m in received) and received[-1] == Clock(1.5)
        stop = threading.Event()

        def stream() -> None:  # a clock that ticks 0.5 s every 5 ms of wall time, like the sim
            t = 2.0
            while not stop.wait(0.005):
                pub.put(Clock(t))
                t += 0.5

        ticker = threading.Thread(target=stream)
        ticker.start()
        try:
            assert sub.wait(5.0, until=lambda m: m.time >= 4.0).time >= 4.0
        finally:
            stop.set()
            ticker.join(5.0)
        try:
            sub.wait(0.05)
        except BusTimeoutError as exc:
            assert KEY in str(exc)
        else:
            raise AssertionError("a wait with nothing published returned")
    finally:
        pub.close()
        sub.close()


def test_a_sample_that_does_not_decode_is_dropped_and_reported(session: zenoh.Session) -> None:
    problems: list[str] = []
    sub = Subscriber(session, KEY, Clock, on_error=lambda key, exc: problems.append(key))
    pub = Publisher(session, KEY)
    try:
        _ready(pub, sub)
        session.put(KEY, codec.encode({"time": "late"}, codec.WireFormat.MSGPACK))
        session.put(KEY, b'{"time": 7.0}', encoding=codec.JSON)  # JSON decodes too
        assert wait_until(lambda: sub.latest == Clock(7.0), 5.0, interval=0.01)
        assert sub.dropped == 1 and problems == [KEY]
    finally:
        pub.close()
        sub.close()


def test_the_latest_subscriber_keeps_the_newest_message_and_skips_bad_samples(
    session: zenoh.Session,
) -> None:
    key = "grabber/subtest/latest"
    sub = LatestSubscriber(session, key, Clock)
    pub = Publisher(session, key)
    try:
        assert sub.take() is None

        def seen() -> bool:
            pub.put(Clock(0.0))
            return sub.take() is not None

        assert wait_until(seen, 5.0, interval=0.02)
        for t in (1.0, 2.0, 3.0):
            pub.put(Clock(t))
        assert wait_until(lambda: sub.take() == Clock(3.0), 5.0, interval=0.01)
        first = sub.take()
        assert sub.take() is first  # nothing new: the same message, not decoded again
        session.put(key, b"\xc1 not msgpack", encoding=codec.WireFormat.MSGPACK.value)

        def dropped() -> bool:
            assert sub.take() == Clock(3.0)  # the bad sample never replaces the last good one
            return sub.dropped == 1

        assert wait_until(dropped, 5.0, interval=0.01)
    finally:
        pub.close()
        sub.close()

"""The executor's world lock: re-entrant, and handed to waiters in the order they asked."""

from __future__ import annotations

import statistics
import threading
import time

import pytest
from conftest import wait_until

from services.executor.fair_lock import FairLock


def test_reentrant_in_one_thread() -> None:
    lock = FairLock()
    with lock, lock, lock:
        assert lock.waiting == 0
    with lock:  # fully released above
        pass


def test_release_by_another_thread_is_refused() -> None:
    lock = FairLock()
    errors: list[BaseException] = []

    def release() -> None:
        try:
            lock.release()
        except RuntimeError as exc:
            errors.append(exc)

    with lock:
        thread = threading.Thread(target=release)
        thread.start()
        thread.join(10.0)
    assert len(errors) == 1 and "does not hold" in str(errors[0])


def test_a_thread_that_asks_again_queues_behind_the_waiters() -> None:
    """The holder releases and asks again at once (as the simulation thread does between two
    steps): both threads that were waiting get the lock before it does, in their order."""
    lock = FairLock()
    order: list[str] = []
    lock.acquire()

    def take(name: str) -> None:
        with lock:
            order.append(name)

    first = threading.Thread(target=take, args=("first",))
    first.start()
    assert wait_until(lambda: lock.waiting == 1, 10.0, 0.001)
    second = threading.Thread(target=take, args=("second",))
    second.start()
    assert wait_until(lambda: lock.waiting == 2, 10.0, 0.001)
    lock.release()
    take("holder again")
    for thread in (first, second):
        thread.join(10.0)
        assert not thread.is_alive()
    assert order == ["first", "second", "holder again"]


@pytest.mark.parametrize("holders", [1, 3])
def test_a_waiter_gets_in_between_two_sections_of_a_busy_loop(holders: int) -> None:
    """Threads that hold the lock for busy sections back to back (holding the GIL too) let a
    waiter in after the sections under way: one section per looping thread (the median over 50
    tries: a thread descheduled between its two requests may rarely see more)."""
    lock = FairLock()
    stop = threading.Event()
    sections = [0]

    def loop() -> None:
        while not stop.is_set():
            with lock:
                sections[0] += 1
                end = time.perf_counter() + 0.0005
                while time.perf_counter() < end:  # CPU-bound: keeps the GIL
                    pass

    threads = [threading.Thread(target=loop) for _ in range(holders)]
    for thread in threads:
        thread.start()
    try:
        assert wait_until(lambda: sections[0] > 10, 10.0, 0.001)
        between: list[int] = []
        for _ in range(50):
            with lock:  # the count is read under the lock: no section runs while we hold it
                before = sections[0]
            with lock:
                between.append(sections[0] - before)
    finally:
        stop.set()
        for thread in threads:
            thread.join(10.0)
    assert statistics.median(between) <= holders


def test_hand_over_lets_the_waiters_in_between_two_steps() -> None:
    lock = FairLock()
    order: list[str] = []

    def query() -> None:
        with lock:
            order.append("query")

    with lock:
        order.append("step 1")
        lock.hand_over()  # nobody waits: keeps the lock
        thread = threading.Thread(target=query)
        thread.start()
        assert wait_until(lambda: lock.waiting == 1, timeout=10.0)
        with lock:
            lock.hand_over()  # held twice: cannot let go
        assert order == ["step 1"]
        lock.hand_over()
        order.append("step 2")
    thread.join(10.0)
    assert order == ["step 1", "query", "step 2"]

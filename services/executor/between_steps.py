"""Work that the simulation thread runs between two physics steps while it runs flat out.

A thread that wants the world while the simulation thread steps without pause pays for it several
times: for the world lock (one step, :class:`~services.executor.fair_lock.FairLock`) and for the
interpreter's lock, which a thread that never blocks gives up only at the switch interval: a
query's Zenoh callback, taking the world lock, replying and finishing each waited for it again.
Instead, while the loop runs flat out, work handed to :meth:`BetweenSteps.dispatch` and the
queries of the polled services (:meth:`BetweenSteps.poll`: they wait in a Zenoh channel, with no
Python run at their arrival) are answered on the simulation thread itself after the step under
way, with no hand-over at all. While the loop is paced or at rest (asleep most of the time)
work runs at once on the caller's thread and polled services answer on their own thread.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from typing import Protocol


class Polled(Protocol):
    """A service whose queries wait in a channel (:class:`objectgrabber.bus.service.Service`
    with ``polled=True``)."""

    def serve_pending(self) -> None:
        """Answer the waiting queries on this thread."""

    def pump(self, run: bool) -> None:
        """Whether the service's own thread answers queries as they come."""


class BetweenSteps:
    """A queue of work for the simulation thread, used only while it runs flat out."""

    def __init__(self) -> None:
        self._lock = threading.Lock()  # orders dispatch against the switch to inactive
        self._queue: deque[Callable[[], None]] = deque()
        self._polled: list[Polled] = []
        self._active = False

    def poll(self, service: Polled) -> None:
        """Answer ``service``'s queries between steps while the loop runs flat out."""
        self._polled.append(service)
        service.pump(not self._active)

    def dispatch(self, work: Callable[[], None]) -> None:
        """Run ``work`` between two steps if the simulation thread runs flat out, else now."""
        with self._lock:
            if self._active:
                self._queue.append(work)
                return
        work()

    def run_pending(self) -> None:
        """Run the work queued so far (on the simulation thread, between two steps)."""
        for service in self._polled:
            service.serve_pending()
        queue = self._queue
        while queue:  # only this thread takes from the queue
            queue.popleft()()

    def set_active(self, active: bool) -> None:
        """Whether work waits for the simulation thread from now on; switching it off runs
        what is queued (on the simulation thread)."""
        with self._lock:
            self._active = active
        for service in self._polled:
            service.pump(not active)
        if not active:
            self.run_pending()

    @property
    def active(self) -> bool:
        """Whether work is queued for the simulation thread now."""
        return self._active

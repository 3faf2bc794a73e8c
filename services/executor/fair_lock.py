"""A re-entrant lock handed over in arrival order, so that a thread that releases and re-takes it
in a loop (the simulation thread stepping the world) cannot starve the others (the threads that
answer queries, or a slow camera render).

CPython's ``threading.RLock`` is not fair: a thread that releases it and asks for it again at once
usually gets it back before a waiting thread has even woken up. :class:`FairLock` instead makes the
longest-waiting thread the owner at the moment of release; a thread asking again queues behind it.
A waiter therefore waits for at most the critical sections of the threads queued before it (one
physics step of the simulation thread, say), and a long section (a 50 ms render) delays the
simulation thread by that section only, never by a stream of later queries.
"""

from __future__ import annotations

import threading
from collections import deque
from types import TracebackType


class FairLock:
    """A re-entrant FIFO lock (``with lock: ...``); release hands it to the oldest waiter."""

    def __init__(self) -> None:
        self._state = threading.Lock()  # guards the fields below, held only for a few lines
        self._owner: int | None = None
        self._depth = 0
        self._waiters: deque[tuple[int, threading.Lock]] = deque()
        #: The threads waiting now, oldest first (read only: true while any waits; a holder
        #: working in short steps tests it before :meth:`hand_over`, with no call).
        self.waiters = self._waiters

    def acquire(self) -> bool:
        """Take the lock (again, if this thread holds it), waiting behind earlier waiters."""
        me = threading.get_ident()
        with self._state:
            if self._owner == me:
                self._depth += 1
                return True
            if self._owner is None and not self._waiters:
                self._owner, self._depth = me, 1
                return True
            gate = threading.Lock()
            gate.acquire()
            self._waiters.append((me, gate))
        gate.acquire()  # released by the thread that made us the owner
        return True

    def release(self) -> None:
        """Release one level; the last one hands the lock to the oldest waiter, if any."""
        with self._state:
            if self._owner != threading.get_ident():
                raise RuntimeError("cannot release a FairLock this thread does not hold")
            self._depth -= 1
            if self._depth:
                return
            if self._waiters:
                self._owner, gate = self._waiters.popleft()
                self._depth = 1
                gate.release()
            else:
                self._owner = None

    def hand_over(self) -> None:
        """Let the threads waiting now go first, then take the lock back (for a holder that
        works in many short steps: between two steps, instead of a release and an acquire
        per step). A no-op when nobody waits, or when this thread holds the lock more than
        once (it cannot let go of it then)."""
        if self._waiters and self._depth == 1 and self._owner == threading.get_ident():
            self.release()
            self.acquire()

    @property
    def waiting(self) -> int:
        """How many threads wait for the lock now."""
        return len(self._waiters)

    def __enter__(self) -> FairLock:
        self.acquire()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.release()

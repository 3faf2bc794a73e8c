"""Make sure a Zenoh router answers at a fleet's endpoint: use a running one or start our own.

The supervisor owns the router only if it started it; it restarts an owned router that dies
and stops it on shutdown. If a router it merely *uses* goes away (its owner went down), it
starts its own after a short grace, so the fleet keeps its bus.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from compose.errors import RouterError
from compose.logs import LogSink, pump
from compose.process import create_time, describe_exit, spawn, stop_group
from objectgrabber.bus.errors import AccessDeniedError, NoRouterError
from objectgrabber.bus.session import open_client

#: How long a router we started may take to answer [s].
ROUTER_START_TIMEOUT = 10.0
#: How long the session may be without a router before we start one [s].
LOST_GRACE = 1.0
CHECK_PERIOD = 0.25
#: How long a refusal must last before it counts (a starting router refuses briefly) [s].
REFUSED_GRACE = 2.0


def probe(endpoints: Sequence[str], extra: Mapping[str, Any] | None = None) -> bool:
    """Whether a router answers at ``endpoints`` (opens and closes a client session with the
    settings ``extra``, e.g. credentials). Raises :class:`AccessDeniedError` if one answers
    but refuses the session."""
    try:
        session = open_client(list(endpoints), dict(extra or {}))
    except AccessDeniedError:
        raise
    except NoRouterError:
        return False
    session.close()
    return True


class RouterKeeper:
    """Finds, starts, watches and stops the fleet's router. Call it from the main thread only."""

    def __init__(
        self,
        endpoints: Sequence[str],
        peers: Sequence[str],
        config: Mapping[str, Any],
        sink: Callable[[], LogSink],
        event: Callable[[str], None],
        env: Mapping[str, str] | None = None,
        client_extra: Mapping[str, Any] | None = None,
    ) -> None:
        self.endpoints = list(endpoints)
        #: Settings of our probing client sessions (the fleet's credentials).
        self.client_extra = dict(client_extra or {})
        self.peers = list(peers)
        self.config = dict(config)
        self._sink_factory = sink
        self._sink: LogSink | None = None
        self._event = event
        self._env = env
        self.proc: subprocess.Popen[bytes] | None = None
        self.create_time: float | None = None
        self._pump: threading.Thread | None = None
        self._lost_since: float | None = None
        self._next_try = 0.0
        self._backoff = 0.5
        self._last_check = 0.0

    @property
    def owned(self) -> bool:
        """Whether the router in use is one we started (and it is running)."""
        return self.proc is not None and self.proc.poll() is None

    @property
    def pid(self) -> int | None:
        """PID of the router we started, if any."""
        return self.proc.pid if self.proc is not None else None

    def argv(self) -> list[str]:
        """The router's command line."""
        argv = [sys.executable, "-m", "compose.router"]
        for ep in self.endpoints:
            argv += ["--listen", ep]
        for peer in self.peers:
            argv += ["--peer", peer]
        return [*argv, "--config", json.dumps(self.config)]

    def _start(self) -> None:
        if self._sink is None:
            self._sink = self._sink_factory()
        self.proc = spawn(self.argv(), self._env)
        self.create_time = create_time(self.proc.pid)
        self._pump = threading.Thread(
            target=pump, args=(self.proc.stdout, self._sink), name="log-router", daemon=True
        )
        self._pump.start()
        self._event(f"started a router (pid {self.proc.pid}) on {', '.join(self.endpoints)}")

    def ensure(self, timeout: float = ROUTER_START_TIMEOUT) -> None:
        """Use the router answering at the endpoints, or start one and wait until it answers.

        A router that is still starting accepts TCP before it accepts sessions, which looks
        like a refusal: a refusal counts only once it lasts (:data:`REFUSED_GRACE`, or until
        ``timeout`` for the router we started)."""
        state = self._try()
        settle = time.monotonic() + REFUSED_GRACE
        while isinstance(state, AccessDeniedError) and time.monotonic() < settle:
            time.sleep(0.1)
            state = self._try()
        if isinstance(state, AccessDeniedError):
            raise RouterError(f"cannot use the router: {state}") from state
        if state:
            self._event(f"using the router already running at {', '.join(self.endpoints)}")
            return
        self._start()
        assert self.proc is not None
        deadline = time.monotonic() + timeout
        while (state := self._try()) is not True:
            if self.proc.poll() is not None:
                self._reap()
                lines = self._sink.tail(10) if self._sink else []
                raise RouterError(
                    f"the router we started on {', '.join(self.endpoints)} exited "
                    f"({describe_exit(self.proc.returncode)}): " + " / ".join(lines)
                )
            if time.monotonic() > deadline:
                if isinstance(state, AccessDeniedError):
                    raise RouterError(
                        f"the router we started refuses our own session: {state}"
                    ) from state
                raise RouterError(
                    f"the router we started (pid {self.proc.pid}) does not answer at "
                    f"{', '.join(self.endpoints)} after {timeout:.0f} s"
                )
            time.sleep(0.05)

    def _try(self) -> bool | AccessDeniedError:
        """True if a router answers, False if none does, the error if one refuses us."""
        try:
            return probe(self.endpoints, self.client_extra)
        except AccessDeniedError as exc:
            return exc

    def _probe(self) -> bool:
        """Whether a router answers (one that refuses our credentials answers too)."""
        return self._try() is not False

    def _reap(self) -> None:
        if self._pump is not None:
            self._pump.join(timeout=1.0)
            self._pump = None

    def check(self, connected: Callable[[], bool]) -> None:
        """Watch the router: restart ours if it died; start one if the one we used is gone."""
        now = time.monotonic()
        if now - self._last_check < CHECK_PERIOD:
            return
        self._last_check = now
        if self.proc is not None:
            if self.proc.poll() is None:
                return
            self._reap()
            self._event(f"our router (pid {self.proc.pid}) {describe_exit(self.proc.returncode)}")
            self.proc = None
            self._lost_since = now
            if now >= self._next_try and not self._probe():
                self._restart(now, "restarting it")
            return
        if connected():
            self._lost_since = None
            self._backoff = 0.5
            return
        if self._lost_since is None:
            self._lost_since = now
        if now - self._lost_since < LOST_GRACE or now < self._next_try:
            return
        if self._probe():  # one answers: our session is about to reconnect to it
            self._lost_since = now
            return
        self._restart(now, "starting one")

    def _restart(self, now: float, what: str) -> None:
        self._event(f"no router answers at {', '.join(self.endpoints)}: {what}")
        self._start()
        self._next_try = now + self._backoff
        self._backoff = min(self._backoff * 2, 5.0)

    def stop(self, grace: float = 5.0, hurry: Callable[[], bool] | None = None) -> None:
        """Stop the router we started (if any)."""
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self._event(f"stopping our router (pid {self.proc.pid})")
            stop_group(self.proc, grace, hurry)
        self._reap()
        self.proc = None

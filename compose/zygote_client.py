"""The supervisor's side of :mod:`compose.zygote`: start it, ask it to fork, hear the exits.

:class:`Zygote` starts ``python -m compose.zygote`` (in its own process group, dying with the
supervisor like every child of it) with one end of a ``SOCK_SEQPACKET`` socket pair, and a
thread that reads the zygote's messages. :meth:`Zygote.fork` hands it a service's module, argv
and environment with the write end of a fresh pipe attached (the service's stdout and stderr)
and returns a :class:`ForkedProcess`: a Popen-like handle (``pid``, ``stdout``, ``poll``,
``wait``, ``returncode``) whose exit code the zygote reports, since the supervisor is not the
service's parent. If the zygote dies, the services it forked get SIGTERM (their
``PR_SET_PDEATHSIG``); their handles then report :data:`LOST_EXIT` once the process is gone,
and :meth:`Zygote.fork` raises :class:`ZygoteError` (the supervisor then starts services with
``python -m`` again).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from typing import IO, Any

from compose.errors import ZygoteError
from compose.process import create_time, pid_alive, spawn, stop_group
from compose.zygote import MAX_MESSAGE, send

#: Exit code of a forked service whose zygote died before reporting it.
LOST_EXIT = 255
#: Longest wait for the zygote to serve [s], and for one fork's reply [s] (the zygote may
#: first import that service's module, after those before it).
READY_TIMEOUT = 30.0
FORK_TIMEOUT = 60.0


class ForkedProcess:
    """A service forked by the zygote, handled like a :class:`subprocess.Popen`."""

    def __init__(self, pid: int, stdout: IO[bytes], zygote: Zygote) -> None:
        self.pid = pid
        self.stdout: IO[bytes] | None = stdout
        self.returncode: int | None = None
        self._zygote = zygote
        self._done = threading.Event()
        self._started = create_time(pid)

    def _exited(self, code: int) -> None:
        if self.returncode is None:
            self.returncode = code
        self._done.set()

    def poll(self) -> int | None:
        """The exit code, or None while it runs."""
        if (
            self.returncode is None
            and not self._zygote.alive
            and not pid_alive(self.pid, self._started)
        ):
            self._exited(LOST_EXIT)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        """Wait (bounded by ``timeout`` [s]) for the exit code; raises ``TimeoutExpired``."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout or 0.0)
            self._done.wait(0.1 if left is None else min(left, 0.1))
        assert self.returncode is not None
        return self.returncode


class Zygote:
    """One zygote process and the thread that listens to it; its own output (tracebacks) is
    in ``proc.stdout``."""

    def __init__(self, modules: Sequence[str], env: Mapping[str, str]) -> None:
        """Start ``python -m compose.zygote`` importing ``modules`` (without waiting for it)."""
        mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self._sock = mine
        argv = [sys.executable, "-m", "compose.zygote", "--control", str(theirs.fileno())]
        try:
            self.proc = spawn([*argv, *modules], env, pass_fds=(theirs.fileno(),))
        finally:
            theirs.close()
        self.pid = self.proc.pid
        self.create_time = create_time(self.pid)
        #: How long the zygote took to import all its modules [s], once it has.
        self.import_s: float | None = None
        self.error: str | None = None
        self._ready = threading.Event()
        self._lock = threading.Lock()
        self._next_id = 0
        self._replies: dict[int, dict[str, Any]] = {}
        self._reply = threading.Condition(self._lock)
        self._children: dict[int, ForkedProcess] = {}
        self._exits: dict[int, int] = {}
        self._closed = False
        self._reader = threading.Thread(target=self._read, name="zygote", daemon=True)
        self._reader.start()

    @property
    def alive(self) -> bool:
        """Whether the zygote still answers (its socket is open and it did not fail)."""
        return not self._closed and self.error is None

    def wait_ready(self, timeout: float = READY_TIMEOUT) -> None:
        """Wait until the zygote serves requests. Raises :class:`ZygoteError`."""
        if not self._ready.wait(timeout):
            raise ZygoteError(f"zygote pid {self.pid} not ready after {timeout:g} s")
        if not self.alive:
            raise ZygoteError(f"zygote pid {self.pid}: {self.error or 'exited'}")

    def fork(self, module: str, argv: Sequence[str], env: Mapping[str, str]) -> ForkedProcess:
        """Fork a child that runs ``module`` as ``__main__`` with ``argv`` (after the program
        name) and ``env``; its stdout and stderr go to the handle's ``stdout`` pipe."""
        return self._request({"module": module, "argv": list(argv), "env": dict(env)})

    def _request(self, request: dict[str, Any]) -> ForkedProcess:
        """Send one fork request (``module``, ``argv``, ``env``) and wait for its reply."""
        module = request.get("module")
        self.wait_ready()
        read, write = os.pipe()
        try:
            with self._lock:
                self._next_id += 1
                rid = self._next_id
            request = {"id": rid, **request}
            try:
                send(self._sock, request, [write])
            except OSError as exc:
                self._closed = True
                raise ZygoteError(f"zygote pid {self.pid} gone: {exc}") from exc
        except BaseException:
            os.close(read)
            raise
        finally:
            os.close(write)
        deadline = time.monotonic() + FORK_TIMEOUT  # it may first import the module
        with self._reply:
            while rid not in self._replies and self.alive:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._reply.wait(left)
            reply = self._replies.pop(rid, None)
            if reply is not None and "pid" in reply:
                child = ForkedProcess(int(reply["pid"]), os.fdopen(read, "rb"), self)
                self._children[child.pid] = child
                if child.pid in self._exits:
                    child._exited(self._exits.pop(child.pid))
                return child
        os.close(read)
        why = reply["error"] if reply is not None else self.error or "no reply (gone?)"
        raise ZygoteError(f"zygote pid {self.pid} could not fork {module}: {why}")

    def stop(self, grace: float = 5.0) -> int | None:
        """Close the control socket and stop the zygote's process group; its exit code."""
        self._closed = True
        self._sock.close()
        return stop_group(self.proc, grace)

    def _read(self) -> None:
        try:
            while True:
                data = self._sock.recv(MAX_MESSAGE)
                if not data:
                    break
                self._dispatch(json.loads(data))
        except OSError as exc:  # the zygote went away (not stopped): said by the next fork
            with self._reply:
                if not self._closed and self.error is None:
                    self.error = f"control socket: {exc}"
        finally:
            with self._reply:
                self._closed = True
                self._reply.notify_all()
            self._ready.set()

    def _dispatch(self, message: dict[str, Any]) -> None:
        if "ready" in message:
            self._ready.set()
        elif "imported" in message:
            self.import_s = float(message["imported"])
        elif "exit" in message:
            pid, code = int(message["exit"]), int(message["code"])
            with self._lock:
                child = self._children.pop(pid, None)
                if child is None:
                    self._exits[pid] = code
            if child is not None:
                child._exited(code)
        elif "id" in message:
            with self._reply:
                self._replies[int(message["id"])] = message
                self._reply.notify_all()
        elif "error" in message:
            with self._reply:
                self.error = str(message["error"])
                self._reply.notify_all()
            self._ready.set()

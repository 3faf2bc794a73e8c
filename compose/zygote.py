"""The zygote: one process that imports the services' modules once, then forks each service.

``python -m compose.zygote --control FD MODULE...`` (started by the supervisor, see
:mod:`compose.zygote_client`) says ``ready`` on its control socket ``FD`` (a ``SOCK_SEQPACKET``
Unix socket, one JSON message per packet), then imports each ``MODULE`` in turn, in the
order given (a service's ``services.<name>.__main__``; ``imported`` with the time it took once
all are), with no Zenoh session and no thread of its own, and serves requests between them. A
request waits until its module is imported; before each fork :func:`gc.freeze` keeps what was
imported out of the collector, so its pages stay shared copy-on-write. So the light services
start while the zygote still imports the heavy libraries of the others, on the other core.

- ``{"id": N, "module": M, "argv": [...], "env": {...}}`` with one file descriptor attached
  (the child's stdout and stderr): fork a child, which calls :func:`os.setsid` (its own session
  and process group, as a ``python -m`` service has), gets ``PR_SET_PDEATHSIG`` = SIGTERM (it
  dies with the zygote, which dies with the supervisor), takes that fd as its stdout and stderr,
  ``/dev/null`` as stdin, the argv and environment, and runs ``M`` as ``__main__`` (as
  ``python -m M`` does). Reply ``{"id": N, "pid": P}`` or ``{"id": N, "error": "..."}``.
- Every child that ends is reaped at once (SIGCHLD) and reported: ``{"exit": P, "code": C}``,
  ``C`` as :attr:`subprocess.Popen.returncode` has it (negative: killed by that signal).

It exits when the control socket closes (the supervisor went away) or on SIGTERM. The modules
are imported with ``OPENBLAS_NUM_THREADS=1`` (and the same for OpenMP / MKL) unless the
environment sets them: OpenBLAS otherwise starts its thread pool at import, and threads do not
survive a fork.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import gc
import importlib
import json
import os
import runpy
import select
import signal
import socket
import sys
import threading
import time
import traceback
from collections.abc import Sequence
from typing import Any

#: Environment the zygote sets (unless already set) before it imports anything.
SINGLE_THREADED = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
#: Largest control message [bytes].
MAX_MESSAGE = 1 << 20
PR_SET_PDEATHSIG = 1
_prctl = ctypes.CDLL(None, use_errno=True).prctl if sys.platform.startswith("linux") else None


def send(sock: socket.socket, message: dict[str, Any], fds: Sequence[int] = ()) -> None:
    """Send one JSON message (and ``fds``) as one packet."""
    data = json.dumps(message).encode()
    if fds:
        socket.send_fds(sock, [data], list(fds))
    else:
        sock.send(data)


def _threads() -> int:
    """OS threads of this process now (Python's and native ones)."""
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return threading.active_count()


def _run_child(module: str, argv: list[str], env: dict[str, str], out: int, keep: int) -> None:
    """In the forked child: become a ``python -m module`` process; never returns."""
    code = 1
    try:
        os.setsid()
        if _prctl is not None:
            _prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        if os.getppid() != keep:  # the zygote died before prctl took effect
            os._exit(1)
        signal.set_wakeup_fd(-1)
        for sig in (signal.SIGCHLD, signal.SIGTERM, signal.SIGINT, signal.SIGPIPE):
            signal.signal(sig, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(out, 1)
        os.dup2(out, 2)
        for fd in (null, out):
            os.close(fd)
        sys.stdout = open(1, "w", encoding="utf-8", errors="backslashreplace", closefd=False)  # noqa: SIM115
        sys.stderr = open(2, "w", encoding="utf-8", errors="backslashreplace", closefd=False)  # noqa: SIM115
        unbuffered = bool(env.get("PYTHONUNBUFFERED"))
        sys.stdout.reconfigure(write_through=unbuffered)
        sys.stderr.reconfigure(line_buffering=True, write_through=unbuffered)
        os.environ.clear()
        os.environ.update(env)
        gc.unfreeze()  # the child's own garbage is collected as usual
        sys.argv = [module, *argv]
        # The zygote imported the module; run it afresh as __main__, as ``python -m`` does
        # (its libraries stay imported, so this only executes the module's own code).
        for name in (module, f"{module}.__main__"):
            if name in sys.modules and not hasattr(sys.modules[name], "__path__"):
                del sys.modules[name]
        try:
            runpy.run_module(module, run_name="__main__", alter_sys=True)
            code = 0
        except SystemExit as exc:
            if exc.code is None:
                code = 0
            elif isinstance(exc.code, int):
                code = exc.code
            else:
                print(exc.code, file=sys.stderr)
                code = 1
        except KeyboardInterrupt:  # as python -m does: die by SIGINT itself
            traceback.print_exc()
            sys.stderr.flush()
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGINT)
            code = 128 + int(signal.SIGINT)
        except BaseException:  # reported as python -m would, then exit 1
            traceback.print_exc()
            code = 1
    finally:
        with contextlib.suppress(BaseException):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code & 0xFF)


class _Server:
    """The zygote's loop: import the modules one by one, fork on request (each as soon as its
    module is imported), report exits."""

    def __init__(self, control: socket.socket, modules: Sequence[str]) -> None:
        self.control = control
        self.to_import = list(modules)
        self.pending: list[tuple[dict[str, Any], int]] = []
        self.wake_r, self.wake_w = os.pipe()
        os.set_blocking(self.wake_w, False)
        os.set_blocking(self.wake_r, False)
        self.children: set[int] = set()

    def serve(self) -> int:
        """Serve until the control socket closes (0) or an import fails (1)."""
        signal.set_wakeup_fd(self.wake_w)
        signal.signal(signal.SIGCHLD, lambda *_: None)  # a handler, so the wake-up fd is written
        for sig in (signal.SIGINT, signal.SIGTERM):  # stopped: leave at once, no finalization
            signal.signal(sig, lambda *_: os._exit(0))
        started = time.perf_counter()
        try:
            while True:
                wait = 0.0 if self.to_import else 1.0
                ready, _, _ = select.select([self.control.fileno(), self.wake_r], [], [], wait)
                if self.wake_r in ready:
                    with contextlib.suppress(BlockingIOError):
                        os.read(self.wake_r, 4096)
                self._reap()
                if self.control.fileno() in ready and not self._receive():
                    return 0
                if self.to_import:
                    module = self.to_import.pop(0)
                    try:
                        importlib.import_module(module)
                    except BaseException as exc:  # told to the supervisor (it falls back), logged
                        error = f"importing {module}: {type(exc).__name__}: {exc}"
                        send(self.control, {"error": error})  # first: the log may not be read
                        traceback.print_exc()
                        return 1
                    if not self.to_import:
                        send(self.control, {"imported": time.perf_counter() - started})
                self._fork_ready()
        except (BrokenPipeError, ConnectionResetError):
            return 0

    def _reap(self) -> None:
        while self.children:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                self.children.clear()
                return
            if pid == 0:
                return
            self.children.discard(pid)
            send(self.control, {"exit": pid, "code": os.waitstatus_to_exitcode(status)})

    def _receive(self) -> bool:
        """Queue one request; False once the control socket closed."""
        data, fds, _, _ = socket.recv_fds(self.control, MAX_MESSAGE, 4)
        if not data:
            for fd in fds:
                os.close(fd)
            return False
        request: dict[str, Any] = {}
        try:
            request = json.loads(data)
            if len(fds) != 1:
                raise ValueError(f"a fork request carries one fd (the output); got {len(fds)}")
            request = {  # checked here: nothing may raise in a child before it runs the module
                "id": request.get("id"),
                "module": str(request["module"]),
                "argv": [str(a) for a in request["argv"]],
                "env": {str(k): str(v) for k, v in request["env"].items()},
            }
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            rid = request.get("id") if isinstance(request, dict) else None
            send(self.control, {"id": rid, "error": f"{type(exc).__name__}: {exc}"})
            for fd in fds:
                os.close(fd)
            return True
        self.pending.append((request, fds[0]))
        return True

    def _fork_ready(self) -> None:
        """Fork every queued request whose module is imported (or not one to import)."""
        remaining, waiting = self.pending, []
        while remaining:
            request, out = remaining.pop(0)
            module = str(request["module"])
            if module in self.to_import or f"{module}.__main__" in self.to_import:
                waiting.append((request, out))
                continue
            self.pending = waiting + remaining  # the other requests' fds: the child closes them
            try:
                send(self.control, {"id": request.get("id"), **self._fork(request, out)})
            finally:
                os.close(out)
        self.pending = waiting

    def _fork(self, request: dict[str, Any], out: int) -> dict[str, Any]:
        threads = _threads()
        if threads != 1:
            return {"error": f"the zygote runs {threads} threads; a fork keeps only one"}
        gc.freeze()  # what is imported so far stays out of the collector: its pages stay shared
        me = os.getpid()
        try:
            pid = os.fork()
        except OSError as exc:
            return {"error": f"{type(exc).__name__}: {exc}"}
        if pid == 0:
            try:
                self.control.close()
                for fd in (self.wake_r, self.wake_w, *(fd for _, fd in self.pending)):
                    os.close(fd)
            except BaseException:  # never back into the zygote's loop
                traceback.print_exc()
                os._exit(1)
            _run_child(request["module"], request["argv"], request["env"], out, me)
        self.children.add(pid)
        return {"pid": pid}


def main(argv: Sequence[str] | None = None) -> int:
    """Say ready on the control socket, then import the modules and serve until it closes."""
    parser = argparse.ArgumentParser(prog="python -m compose.zygote", description=__doc__)
    parser.add_argument("--control", type=int, required=True, help="control socket fd")
    parser.add_argument("modules", nargs="*", help="modules to import, in this order")
    args = parser.parse_args(argv)
    for key, value in SINGLE_THREADED.items():
        os.environ.setdefault(key, value)
    control = socket.socket(fileno=args.control)
    send(control, {"ready": True, "pid": os.getpid()})
    code = _Server(control, args.modules).serve()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)  # skip finalizing the imported extensions (nanobind reports "leaks" then)


if __name__ == "__main__":
    sys.exit(main())

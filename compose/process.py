"""Child processes that cannot outlive their parent, and stopping them in escalating steps.

Each child runs in its own process group (so a Ctrl-C in the terminal reaches only the
supervisor, which stops the children in order) and, on Linux, gets ``PR_SET_PDEATHSIG`` =
SIGTERM: if the supervisor dies, even by ``kill -9``, the kernel sends every child SIGTERM.
The kernel ties that signal to the *thread* that forked the child, so spawn only from a thread
that lives as long as the supervisor (its main thread).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from typing import IO, Protocol

PR_SET_PDEATHSIG = 1
_libc = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None
# Looked up once here: a forked child must not call dlsym/dlopen.
_prctl = _libc.prctl if _libc is not None else None


class ChildProcess(Protocol):
    """What the supervisor needs of a service's process: a :class:`subprocess.Popen`, or a
    :class:`compose.zygote_client.ForkedProcess` (a child of the zygote)."""

    pid: int
    returncode: int | None
    stdout: IO[bytes] | None

    def poll(self) -> int | None:
        """The exit code, or None while it runs."""
        ...

    def wait(self, timeout: float | None = None) -> int:
        """Wait (bounded) for the exit code."""
        ...


def _die_with_parent(parent_pid: int) -> Callable[[], None]:
    def preexec() -> None:
        if _prctl is not None:
            _prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        if os.getppid() != parent_pid:  # the parent died before prctl took effect
            os._exit(1)

    return preexec


def spawn(
    argv: Sequence[str],
    env: Mapping[str, str] | None = None,
    *,
    die_with_parent: bool = True,
    stdout: int | None = subprocess.PIPE,
    pass_fds: Sequence[int] = (),
) -> subprocess.Popen[bytes]:
    """Start ``argv`` in a new process group, stdout and stderr merged into one pipe (and
    ``pass_fds`` kept open in it)."""
    return subprocess.Popen(
        list(argv),
        stdin=subprocess.DEVNULL,
        stdout=stdout,
        stderr=subprocess.STDOUT,
        env=dict(env) if env is not None else None,
        process_group=0,
        preexec_fn=_die_with_parent(os.getpid()) if die_with_parent else None,
        close_fds=True,
        pass_fds=tuple(pass_fds),
    )


def describe_exit(code: int | None) -> str:
    """``exit code 2`` / ``killed by SIGKILL`` / ``running``."""
    if code is None:
        return "running"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def group_alive(pgid: int) -> bool:
    """Whether any process of process group ``pgid`` still exists."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _signal_group(pgid: int, sig: signal.Signals) -> None:
    with contextlib.suppress(ProcessLookupError):  # already gone: nothing to signal
        os.killpg(pgid, sig)


def stop_group(
    proc: ChildProcess,
    grace: float = 5.0,
    hurry: Callable[[], bool] | None = None,
) -> int | None:
    """Stop ``proc`` and its process group: SIGINT, SIGTERM after ``grace``/2, SIGKILL after
    ``grace`` (each followed by SIGCONT, so a stopped process sees it). ``hurry()`` true (e.g. a
    second Ctrl-C) jumps to SIGKILL. Returns the exit code."""
    pgid = proc.pid
    steps = ((signal.SIGINT, grace / 2), (signal.SIGTERM, grace / 2), (signal.SIGKILL, 5.0))
    for sig, wait in steps:
        if hurry is not None and hurry():
            sig = signal.SIGKILL
        if proc.poll() is not None and not group_alive(pgid):
            break
        _signal_group(pgid, sig)
        if sig != signal.SIGKILL:
            _signal_group(pgid, signal.SIGCONT)
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            if proc.poll() is not None and not group_alive(pgid):
                return proc.returncode
            if hurry is not None and hurry() and sig != signal.SIGKILL:
                break
            time.sleep(0.02)
    return proc.wait(timeout=5.0)


def spawn_detached(argv: Sequence[str], output: int) -> subprocess.Popen[bytes]:
    """Start ``argv`` in a new session (no controlling terminal), output to the fd ``output``."""
    return subprocess.Popen(
        list(argv),
        stdin=subprocess.DEVNULL,
        stdout=output,
        stderr=subprocess.STDOUT,
        start_new_session=True,
        close_fds=True,
    )


def pid_alive(pid: int, create_time: float | None = None) -> bool:
    """Whether ``pid`` runs (and, if given, is the process that started at ``create_time``)."""
    import psutil

    try:
        p = psutil.Process(pid)
        if p.status() == psutil.STATUS_ZOMBIE:
            return False
        return create_time is None or abs(p.create_time() - create_time) < 0.05
    except psutil.NoSuchProcess:
        return False


def create_time(pid: int) -> float | None:
    """The start time of ``pid`` as psutil reports it, or None if it is gone."""
    import psutil

    try:
        return float(psutil.Process(pid).create_time())
    except psutil.NoSuchProcess:
        return None


def kill_group_if(pid: int, started: float | None, sig: signal.Signals = signal.SIGKILL) -> bool:
    """Signal process group ``pid`` if its leader is still the process started at ``started``
    (guards against PID reuse); True if it signalled."""
    if not pid_alive(pid, started):
        return False
    _signal_group(pid, sig)
    return True

"""Stopping a fleet from another shell (``grabber down``), through its run folder only.

The supervisor's PID is in ``<root>/<fleet>/supervisor.json`` and it holds
``supervisor.lock`` while it runs, so this works with the router gone. ``stop_fleet`` sends the
supervisor SIGTERM and waits (bounded) for it to stop its services and release the lock. If it
does not, or it was killed with ``kill -9`` and left its state file behind, every process
recorded in the state file that still runs (checked by PID *and* start time) is killed.
"""

from __future__ import annotations

import contextlib
import os
import signal
import time
from pathlib import Path
from typing import Any

from compose.errors import NotRunningError, StopTimeoutError
from compose.process import group_alive, kill_group_if, pid_alive
from compose.runfolder import FleetLock, read_state, remove_state

DEFAULT_WAIT = 30.0


def recorded_processes(state: dict[str, Any]) -> list[tuple[str, int, float | None]]:
    """``(what, pid, start time)`` of every process a state file names, services first."""
    found = [
        (name, int(svc["pid"]), svc.get("create_time"))
        for name, svc in state.get("services", {}).items()
        if svc.get("pid")
    ]
    router = state.get("router") or {}
    if router.get("pid"):
        found.append(("router", int(router["pid"]), router.get("create_time")))
    zygote = state.get("zygote") or {}
    if zygote.get("pid"):
        found.append(("zygote", int(zygote["pid"]), zygote.get("create_time")))
    return found


def sweep(state: dict[str, Any], wait: float = 3.0) -> list[str]:
    """Stop what the state file names that still runs (SIGTERM, then SIGKILL); their names."""
    hit = [
        (what, pid)
        for what, pid, started in recorded_processes(state)
        if kill_group_if(pid, started, signal.SIGTERM)
    ]
    deadline = time.monotonic() + wait
    while time.monotonic() < deadline and any(group_alive(pid) for _, pid in hit):
        time.sleep(0.05)
    for _, pid in hit:
        if group_alive(pid):
            kill_group_if(pid, None, signal.SIGKILL)
    return [what for what, _ in hit]


def stop_fleet(fleet: str, root: Path, wait: float = DEFAULT_WAIT) -> str:
    """Stop the supervisor of ``fleet`` and everything it started; a sentence saying what
    happened. :class:`NotRunningError` if none runs, :class:`StopTimeoutError` if it had to be
    killed."""
    lock = FleetLock(fleet, root)
    state = read_state(fleet, root)
    if not lock.held_by_other():
        if state is None:
            raise NotRunningError(f"fleet {fleet!r} is not up here (nothing in {root / fleet})")
        left = sweep(state)
        remove_state(fleet, root)
        extra = f"; stopped what it left behind: {', '.join(left)}" if left else ""
        return f"fleet {fleet}: its supervisor (pid {state.get('pid')}) was already gone{extra}"
    deadline = time.monotonic() + 2.0
    while state is None and time.monotonic() < deadline:  # it is just starting
        time.sleep(0.05)
        state = read_state(fleet, root)
    if state is None:
        raise NotRunningError(f"fleet {fleet!r}: its supervisor holds the lock but wrote no state")
    pid = int(state["pid"])
    started = state.get("create_time")
    if pid_alive(pid, started):
        signal_supervisor(pid, signal.SIGTERM)
    deadline = time.monotonic() + wait
    while (lock.held_by_other() or pid_alive(pid, started)) and time.monotonic() < deadline:
        time.sleep(0.02)
    if lock.held_by_other() or pid_alive(pid, started):
        signal_supervisor(pid, signal.SIGKILL)
        left = sweep(read_state(fleet, root) or state)
        remove_state(fleet, root)
        raise StopTimeoutError(
            f"fleet {fleet}: supervisor pid {pid} did not stop within {wait:g} s; killed it"
            + (f" and {', '.join(left)}" if left else "")
        )
    left = sweep(state)
    extra = f"; stopped what it left behind: {', '.join(left)}" if left else ""
    return f"fleet {fleet} stopped (supervisor pid {pid}){extra}"


def signal_supervisor(pid: int, sig: signal.Signals) -> None:
    """Send ``sig`` to the supervisor process itself (not its group: a shell may share it)."""
    with contextlib.suppress(ProcessLookupError):  # it may have ended by itself meanwhile
        os.kill(pid, sig)

"""Where a supervisor keeps its logs, its state file and its lock.

Layout (the root is ``$GRABBER_RUN_DIR``, else ``$XDG_STATE_HOME/objectgrabber/runs``, else
``~/.local/state/objectgrabber/runs``)::

    <root>/<fleet>/
        supervisor.lock      flock held by the running supervisor (released when it dies)
        supervisor.json      its PID, endpoint, run folder and every process's PID and state
        supervisor.out       stdout of a ``grabber up --detach`` supervisor
        latest -> <run>      symlink to the newest run
        <run>/               one per ``grabber up``, named YYYYmmdd-HHMMSS.ffffff
            supervisor.log   the supervisor's own events (state changes, errors)
            router.log       the router it started, if it started one
            <service>.log    one per service, restarts appended; lines "<ISO time> <text>"
            zenoh-client.json5  Zenoh settings given to its services (the shorter lease)

Only the newest :data:`KEEP_RUNS` runs of a fleet are kept.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import time
from datetime import datetime
from pathlib import Path
from typing import Any

from compose.errors import FleetRunningError

RUN_DIR_ENV = "GRABBER_RUN_DIR"
KEEP_RUNS = 20
LATEST = "latest"
STATE_FILE = "supervisor.json"
LOCK_FILE = "supervisor.lock"
DETACHED_OUT = "supervisor.out"


def run_root(override: str | os.PathLike[str] | None = None) -> Path:
    """The folder holding every fleet's runs (see the module docstring)."""
    if override:
        return Path(override).expanduser()
    if os.environ.get(RUN_DIR_ENV):
        return Path(os.environ[RUN_DIR_ENV]).expanduser()
    state_home = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(state_home) / "objectgrabber" / "runs"


def fleet_dir(fleet: str, root: Path) -> Path:
    """``<root>/<fleet>``."""
    return root / fleet


def latest_run(fleet: str, root: Path) -> Path | None:
    """The newest run folder of ``fleet``, or None if it never ran here."""
    link = fleet_dir(fleet, root) / LATEST
    return link.resolve() if link.is_dir() else None


def runs(fleet: str, root: Path) -> list[Path]:
    """Every kept run folder of ``fleet``, oldest first."""
    base = fleet_dir(fleet, root)
    if not base.is_dir():
        return []
    return sorted(
        p for p in base.iterdir() if p.is_dir() and not p.is_symlink() and p.name[:1].isdigit()
    )


def new_run(fleet: str, root: Path) -> Path:
    """Create a run folder, point ``latest`` at it and prune old runs."""
    base = fleet_dir(fleet, root)
    base.mkdir(parents=True, exist_ok=True)
    run = base / datetime.now().strftime("%Y%m%d-%H%M%S.%f")
    while run.exists():  # two runs within one microsecond: never, but be exact
        time.sleep(1e-6)
        run = base / datetime.now().strftime("%Y%m%d-%H%M%S.%f")
    run.mkdir()
    tmp = base / f".{LATEST}.{os.getpid()}"
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    tmp.symlink_to(run.name)
    os.replace(tmp, base / LATEST)
    for old in runs(fleet, root)[:-KEEP_RUNS]:
        shutil.rmtree(old)
    return run


def write_state(fleet: str, root: Path, state: dict[str, Any]) -> None:
    """Write ``supervisor.json`` atomically."""
    path = fleet_dir(fleet, root) / STATE_FILE
    tmp = path.with_name(f".{STATE_FILE}.{os.getpid()}")
    tmp.write_text(json.dumps(state, indent=2))
    os.replace(tmp, path)


def read_state(fleet: str, root: Path) -> dict[str, Any] | None:
    """The content of ``supervisor.json``, or None if there is none."""
    path = fleet_dir(fleet, root) / STATE_FILE
    try:
        data: dict[str, Any] = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    return data


def remove_state(fleet: str, root: Path) -> None:
    """Delete ``supervisor.json`` (the supervisor ended)."""
    with contextlib.suppress(FileNotFoundError):
        (fleet_dir(fleet, root) / STATE_FILE).unlink()


def supervised_fleets(root: Path) -> list[str]:
    """Fleets that have a ``supervisor.json`` under ``root`` (running, or killed with -9)."""
    if not root.is_dir():
        return []
    return sorted(p.parent.name for p in root.glob(f"*/{STATE_FILE}"))


class FleetLock:
    """The exclusive lock a supervisor holds for its fleet name (``fcntl.flock``)."""

    def __init__(self, fleet: str, root: Path) -> None:
        self.fleet = fleet
        self.path = fleet_dir(fleet, root) / LOCK_FILE
        self._fd: int | None = None

    def try_acquire(self) -> bool:
        """Take the lock if free; False if another process holds it."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return False
        self._fd = fd
        return True

    def acquire(self, holder: dict[str, Any] | None = None) -> None:
        """Take the lock or raise :class:`FleetRunningError` naming the holder's PID."""
        if not self.try_acquire():
            pid = (holder or {}).get("pid", "?")
            raise FleetRunningError(
                f"fleet {self.fleet!r} is already up here (supervisor pid {pid}); "
                f"`grabber down {self.fleet}` first, or run it under another --name"
            )

    def release(self) -> None:
        """Release the lock (also released by the kernel when the process dies)."""
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def held_by_other(self) -> bool:
        """Whether another process holds the lock now."""
        if not self.path.exists():
            return False
        if self.try_acquire():
            self.release()
            return False
        return True

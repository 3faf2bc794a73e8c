"""Run a whole fleet from a test: ``with Fleet("ur10") as fleet: ...``.

The supervisor runs as a subprocess (``grabber up``), exactly as users run it, on a free
loopback port unless told otherwise and with its run folder in a temporary directory. Every
wait is bounded; on exit everything the fleet started is stopped, and anything still running
after that (which would be a bug) is killed and reported.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

from compose.control import recorded_processes, sweep
from compose.errors import SupervisorError
from compose.fleet import load_fleet
from compose.process import create_time, pid_alive, spawn
from compose.runfolder import RUN_DIR_ENV, latest_run, read_state


class FleetStartError(SupervisorError):
    """The fleet under test did not become ready; the message holds the supervisor's output."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_endpoint() -> str:
    """``tcp/127.0.0.1:<free port>``."""
    return f"tcp/127.0.0.1:{free_port()}"


class Fleet:
    """A fleet under test: ``grabber up`` in a subprocess, ready on entry, stopped on exit.

    ``overrides`` maps ``"service.option"`` to a value (``--set``); ``name`` renames the fleet;
    ``env`` adds environment variables (e.g. ``PYTHONPATH`` for test-only service modules).
    ``wrapper`` prefixes the command line with a program that execs it in place, e.g.
    ``["ip", "netns", "exec", NS]`` to run the fleet in a network namespace.
    The supervisor gets SIGTERM if the thread that created the Fleet ends (PR_SET_PDEATHSIG).
    """

    def __init__(
        self,
        fleet: str = "ur10",
        *,
        endpoint: str | None = None,
        name: str | None = None,
        overrides: Mapping[str, Any] | None = None,
        run_dir: str | os.PathLike[str] | None = None,
        ready_timeout: float = 60.0,
        lease: float | None = None,
        extra_args: Sequence[str] = (),
        env: Mapping[str, str] | None = None,
        wrapper: Sequence[str] = (),
    ) -> None:
        self.fleet = fleet
        self.wrapper = list(wrapper)
        self.endpoint = endpoint or free_endpoint()
        self.name = name or load_fleet(fleet).name
        self.overrides = {k: v for k, v in (overrides or {}).items()}
        self._own_run_dir = run_dir is None
        self.run_root = Path(run_dir) if run_dir else Path(tempfile.mkdtemp(prefix="grabber-run-"))
        self.ready_timeout = ready_timeout
        self.lease = lease
        self.extra_args = list(extra_args)
        self.env = {**os.environ, **(env or {}), RUN_DIR_ENV: str(self.run_root)}
        self.proc: subprocess.Popen[bytes] | None = None
        self.output: list[str] = []
        self._ready = threading.Event()
        self._reader: threading.Thread | None = None
        self._seen_pids: dict[str, tuple[int, float | None]] = {}
        self._launched_at = 0.0

    # ------------------------------------------------------------ lifecycle

    def argv(self) -> list[str]:
        """The ``grabber up`` command line."""
        argv = [*self.wrapper, sys.executable, "-m", "objectgrabber.cli.main", "up", self.fleet]
        argv += ["--name", self.name, "--connect", self.endpoint]
        for key, value in self.overrides.items():
            argv += ["--set", f"{key}={value}" if value is not None else key]
        if self.lease is not None:
            argv += ["--lease", str(self.lease)]
        return argv + self.extra_args

    def start(self) -> Fleet:
        """Start the supervisor and wait (bounded) until the fleet is ready."""
        self.launch()
        return self.wait_ready()

    def launch(self) -> Fleet:
        """Start the supervisor without waiting (then :meth:`wait_ready`)."""
        self.proc = spawn(self.argv(), self.env)
        pattern = re.compile(rf"\bfleet {re.escape(self.name)} ready\b")
        self._reader = threading.Thread(
            target=self._read, args=(self.proc, pattern), name="fleet-output", daemon=True
        )
        self._reader.start()
        self._launched_at = time.monotonic()
        return self

    def wait_ready(self) -> Fleet:
        """Wait until the launched fleet is ready (bounded by ``ready_timeout`` from launch);
        stop it and raise :class:`FleetStartError` with its output otherwise."""
        if self.proc is None:
            raise SupervisorError(f"fleet {self.name}: wait_ready() before launch()")
        deadline = self._launched_at + self.ready_timeout
        while not self._ready.wait(0.05):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                why = (
                    f"exited ({self.proc.returncode})"
                    if self.proc.poll() is not None
                    else f"not ready after {self.ready_timeout:g} s"
                )
                self.stop()
                raise FleetStartError(
                    f"fleet {self.name} {why}; supervisor output:\n" + "\n".join(self.output[-40:])
                )
        return self

    @property
    def ready(self) -> bool:
        """Whether the supervisor said the fleet is ready."""
        return self._ready.is_set()

    def _read(self, proc: subprocess.Popen[bytes], pattern: re.Pattern[str]) -> None:
        assert proc.stdout is not None
        for raw in proc.stdout:
            line = raw.decode("utf-8", "replace").rstrip("\n")
            self.output.append(line)
            if pattern.search(line):
                self._ready.set()

    def stop(self, timeout: float = 30.0) -> int | None:
        """Stop the supervisor (SIGTERM, bounded) and make sure nothing it started survives.
        Returns its exit code; raises :class:`SupervisorError` naming any survivor."""
        if self.proc is None:
            return None
        self._remember_pids()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        if self._reader is not None:
            self._reader.join(timeout=5.0)
        survivors = self._survivors(wait=5.0)
        if survivors:
            state = {
                "services": {n: {"pid": p, "create_time": t} for n, (p, t) in survivors.items()}
            }
            sweep(state)
            raise SupervisorError(f"fleet {self.name}: still running after stop: {survivors}")
        return self.proc.returncode

    def __enter__(self) -> Fleet:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()
        if self._own_run_dir and exc_type is None:
            shutil.rmtree(self.run_root, ignore_errors=True)

    # ------------------------------------------------------------ looking in

    @property
    def supervisor_pid(self) -> int | None:
        """PID of the supervisor process."""
        return self.proc.pid if self.proc is not None else None

    def state_file(self) -> dict[str, Any]:
        """Our supervisor's ``supervisor.json`` now (empty once it stopped, and when the file is
        another supervisor's: a fleet of the same name already running, whose processes
        :meth:`stop` must never touch)."""
        state = read_state(self.name, self.run_root) or {}
        if self.proc is None or state.get("pid") != self.proc.pid:
            return {}
        return state

    def states(self) -> dict[str, str]:
        """``{service: state}`` as the supervisor sees it now."""
        return {n: s["state"] for n, s in self.state_file().get("services", {}).items()}

    def pids(self) -> dict[str, int]:
        """``{service: pid}`` of the services' current processes."""
        self._remember_pids()
        return {
            n: int(s["pid"])
            for n, s in self.state_file().get("services", {}).items()
            if s.get("pid")
        }

    @property
    def router_pid(self) -> int | None:
        """PID of the router this fleet's supervisor started, None if it used a running one."""
        router = self.state_file().get("router") or {}
        return int(router["pid"]) if router.get("owned") and router.get("pid") else None

    @property
    def zygote_pid(self) -> int | None:
        """PID of the supervisor's zygote (services are its children), None if it has none."""
        zygote = self.state_file().get("zygote") or {}
        return int(zygote["pid"]) if zygote.get("pid") else None

    def all_pids(self) -> list[int]:
        """Every process of the fleet: supervisor, zygote, services and (if it started it) the
        router."""
        self._remember_pids()
        return [p for p, _ in self._seen_pids.values()]

    def run_dir(self) -> Path:
        """The run folder of this fleet's latest run."""
        run = latest_run(self.name, self.run_root)
        if run is None:
            raise SupervisorError(f"fleet {self.name}: no run folder in {self.run_root}")
        return run

    def log(self, service: str) -> str:
        """The log file of ``service`` (or ``supervisor``, ``router``) of the latest run."""
        return (self.run_dir() / f"{service}.log").read_text(errors="replace")

    def wait_state(self, service: str, state: str, timeout: float = 10.0) -> float:
        """Wait (bounded) until ``service`` is in ``state``; the seconds it took."""
        start = time.monotonic()
        deadline = start + timeout
        while time.monotonic() < deadline:
            if self.states().get(service) == state:
                return time.monotonic() - start
            time.sleep(0.02)
        raise SupervisorError(
            f"fleet {self.name}: {service} not {state} after {timeout:g} s (states {self.states()})"
        )

    def _remember_pids(self) -> None:
        if self.proc is not None:
            self._seen_pids.setdefault("supervisor", (self.proc.pid, create_time(self.proc.pid)))
        for what, pid, started in recorded_processes(self.state_file()):
            self._seen_pids[f"{what}:{pid}"] = (pid, started)

    def _survivors(self, wait: float) -> dict[str, tuple[int, float | None]]:
        deadline = time.monotonic() + wait
        while True:
            alive = {k: v for k, v in self._seen_pids.items() if pid_alive(*v)}
            if not alive or time.monotonic() > deadline:
                return alive
            time.sleep(0.05)


def wait_all_ready(*fleets: Fleet) -> None:
    """Wait (bounded by the longest ``ready_timeout``) until every launched fleet is ready,
    e.g. the parts of a multi-host fleet, which wait for each other's services. If one exits
    or time runs out, stop them all and raise :class:`FleetStartError` with every output."""
    deadline = time.monotonic() + max(f.ready_timeout for f in fleets)
    while not all(f.ready for f in fleets):
        failed = [f for f in fleets if f.proc is None or f.proc.poll() is not None]
        if failed or time.monotonic() > deadline:
            for fleet in fleets:
                fleet.stop()
            why = "exited" if failed else "not ready in time"
            outputs = "\n".join(
                f"--- {f.name} ({' '.join(f.wrapper) or 'here'}):\n" + "\n".join(f.output[-30:])
                for f in fleets
            )
            raise FleetStartError(f"fleets {why}; supervisor outputs:\n{outputs}")
        time.sleep(0.05)

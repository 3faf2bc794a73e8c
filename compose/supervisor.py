"""The supervisor behind ``grabber up``: one fleet's router, services, logs and states.

It makes sure a router answers at the fleet's endpoint (see :mod:`compose.router_keeper`),
starts every service at once as ``python -m <module> --fleet NAME --fleet-file PATH --connect EP
<args>`` (each loads what it needs, then waits for the services in its ``depends`` before it
declares itself ready: see :func:`services.runtime.run_node`), and counts a service ready when
its liveliness token ``grabber/<fleet>/<service>`` appears. A service that does not get there
within its ``ready_timeout`` — counted from the moment its dependencies are ready — (or exits
first) stops the whole start-up with an error that shows its last log lines. Once the fleet is
up, a service that exits is restarted after 0.5 s, 1 s, 2 s … (at most
``max_restarts`` times in a row; a service that stayed ready for :data:`STABLE_AFTER` seconds
starts counting again), then marked ``failed``.

States: ``waiting`` (for a dependency on another host), ``starting`` (loading, then waiting for
its local dependencies), ``ready``, ``restarting``, ``failed``,
``stopped``, and ``stale``: the process runs but its token is gone, e.g. it is frozen
(SIGSTOP) and its Zenoh session's lease expired. The supervisor gives its services a lease of
:data:`DEFAULT_LEASE` seconds (Zenoh's default is 10 s) through a generated
``GRABBER_ZENOH_CONFIG`` file, so a frozen service turns stale within that time.

A fleet file with ``[security]`` gets its credentials and TLS files into that configuration
file and into the router we start (with its access control; see :mod:`compose.security`). A
fleet file with ``[hosts]`` is run one host at a time: this supervisor runs the part of
:func:`compose.hosts.choose_host` (``$GRABBER_HOST`` or the host whose address is local), and a
dependency that runs on another host is ready when its liveliness token arrives over the
linked routers.

The states are served as JSON on ``grabber/<fleet>/_supervisor/state`` (``grabber list``;
``_supervisor/<host>/state`` for a host's part) and
written to ``supervisor.json`` in the fleet's run folder (:mod:`compose.runfolder`), which is
also how ``grabber down`` finds the supervisor's PID. On SIGINT / SIGTERM / SIGHUP the services
are stopped in reverse start order (SIGINT, SIGTERM, SIGKILL; a second signal hurries it), then
the router if we started it.
"""

from __future__ import annotations

import enum
import json
import os
import shlex
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from types import FrameType
from typing import Any, TextIO

import zenoh

from compose.errors import (
    FleetRunningError,
    ReadinessTimeoutError,
    ServiceStartError,
    SupervisorError,
    ZygoteError,
)
from compose.fleet import FleetError, FleetSpec, ServiceSpec
from compose.hosts import HOST_ENV, choose_host
from compose.logs import Console, LogSink, pump
from compose.process import ChildProcess, create_time, describe_exit, spawn, stop_group
from compose.router_keeper import RouterKeeper
from compose.runfolder import FleetLock, new_run, read_state, remove_state, write_state
from compose.security import check_endpoints, client_settings, config_text, router_settings
from compose.security import write_private as write_private_file
from compose.zygote_client import Zygote
from objectgrabber.bus.session import CONFIG_ENV, ENDPOINT_ENV, open_client
from schemas import keys

#: Zenoh lease given to supervised services [s]; 0 keeps Zenoh's default (10 s).
DEFAULT_LEASE = 3.0
#: Grace period when stopping a service [s]: SIGINT, SIGTERM at half of it, SIGKILL at the end.
DEFAULT_GRACE = 5.0
#: First restart delay [s]; doubles with every restart in a row, up to BACKOFF_MAX.
BACKOFF_FIRST = 0.5
BACKOFF_MAX = 8.0
#: A service ready this long [s] before it exits has its restart count reset.
STABLE_AFTER = 30.0
TICK = 0.05
#: The loop's period once the fleet is ready [s]: a service's exit wakes it at once (its output
#: ends), a liveliness token's change too; the tick itself only polls what has no event.
IDLE_TICK = 0.25
#: How long the supervisor asks the router whether a token it saw deleted is still live [s].
TOKEN_CHECK_TIMEOUT = 1.0


class ServiceState(enum.StrEnum):
    """What the supervisor knows about one service."""

    WAITING = "waiting"
    STARTING = "starting"
    READY = "ready"
    RESTARTING = "restarting"
    STALE = "stale"
    FAILED = "failed"
    STOPPED = "stopped"


@dataclass
class _Service:
    name: str
    spec: ServiceSpec
    sink: LogSink
    state: ServiceState = ServiceState.WAITING
    proc: ChildProcess | None = None
    create_time: float | None = None
    pump: threading.Thread | None = None
    spawned_at: float = 0.0
    #: When it was asked for [s, monotonic]: a fork may wait for the zygote's imports first.
    asked_at: float = 0.0
    #: When its ready_timeout started [s, monotonic]: at spawn, or once its dependencies were
    #: ready if that came later.
    clock_from: float = 0.0
    ready_at: float | None = None
    restarts: int = 0
    next_start: float = 0.0
    last_exit: int | None = None


class Supervisor:
    """Runs one fleet until it is told to stop; see the module docstring."""

    def __init__(
        self,
        spec: FleetSpec,
        root: Path,
        *,
        name: str | None = None,
        endpoints: Sequence[str] | None = None,
        lease: float = DEFAULT_LEASE,
        grace: float = DEFAULT_GRACE,
        console: TextIO | None = None,
        host: str | None = None,
        zygote: bool = True,
    ) -> None:
        self.spec = spec
        self.name = keys.check_name(name or spec.name)
        self.root = root
        self.endpoints = list(endpoints or [spec.router.endpoint])
        #: The host whose part of a multi-host fleet this supervisor runs ("" if none).
        self.host = host or ""
        self.lease = lease
        self.grace = grace
        self.order = spec.start_order()
        self.run_dir: Path | None = None
        self.status = "starting"
        self._stream = console if console is not None else sys.stdout
        self._console = Console(None)
        self._sink: LogSink | None = None
        self._services: dict[str, _Service] = {}
        self._lock = threading.Lock()
        self._tokens: dict[str, float] = {}
        self._wake = threading.Event()
        self._stop_requested = False
        self._hurry = False
        self._stopping = False
        self._session: zenoh.Session | None = None
        self._declared: list[Any] = []
        self._router: RouterKeeper | None = None
        self._child_env: dict[str, str] = {}
        #: Fork services from a zygote (see :mod:`compose.zygote`); False: ``python -m`` each.
        self.use_zygote = zygote
        self._zygote: Zygote | None = None
        self._zygote_log: LogSink | None = None
        self._zygote_pump: threading.Thread | None = None
        self._zygote_told = False
        self._client_extra: dict[str, Any] = {}
        self._router_settings: dict[str, Any] = {}
        self._waiting_remote: set[tuple[str, str]] = set()
        self._started = time.monotonic()
        self._started_wall = datetime.now().astimezone().isoformat(timespec="seconds")
        self._create_time = create_time(os.getpid())

    # ----------------------------------------------------------------- public

    def request_stop(self) -> None:
        """Ask :meth:`run` to stop the fleet (a second request hurries: SIGKILL)."""
        if self._stop_requested:
            self._hurry = True
        self._stop_requested = True

    def states(self) -> dict[str, str]:
        """``{service: state}`` now."""
        with self._lock:
            return {n: str(self._services[n].state) for n in self.order if n in self._services}

    def run(self) -> int:
        """Start the fleet, supervise it until stopped, stop it. Raises on a failed start-up."""
        self._prepare()
        lock = FleetLock(self.name, self.root)
        lock.acquire(read_state(self.name, self.root))
        try:
            self._open_run()
            previous = self._install_signals()
            try:
                return self._run()
            finally:
                self._shutdown()
                self._restore_signals(previous)
        finally:
            remove_state(self.name, self.root)
            lock.release()

    # ---------------------------------------------------------------- set-up

    def _prepare(self) -> None:
        """Pick this host's part of a multi-host fleet; compile the security settings."""
        try:
            if self.spec.hosts:
                whole = self.spec
                self.host = choose_host(whole, self.host or None)
                self.spec = whole.part(self.host)
                if self.endpoints == [whole.router.endpoint]:
                    self.endpoints = [self.spec.router.endpoint]
                self.order = self.spec.start_order()
            self._client_extra = client_settings(self.spec)
            self._router_settings = router_settings(self.spec, self.name)
            check_endpoints(self.spec, [*self.endpoints, *self.spec.router.peers], False)
        except SupervisorError:
            raise
        except FleetError as exc:
            raise SupervisorError(str(exc)) from exc

    @property
    def _supervisor_token(self) -> str:
        """``_supervisor`` or, for a host's part, ``_supervisor/<host>``."""
        return f"{keys.SUPERVISOR}/{self.host}" if self.host else keys.SUPERVISOR

    def _open_run(self) -> None:
        self.run_dir = new_run(self.name, self.root)
        width = max([len(n) for n in self.order] + [len("supervisor")])
        self._console = Console(self._stream, width)
        self._sink = LogSink(self.run_dir / "supervisor.log", "supervisor", self._console)
        for name in self.order:
            sink = LogSink(self.run_dir / f"{name}.log", name, self._console)
            self._services[name] = _Service(name, self.spec.services[name], sink)
        self._child_env = self._make_child_env()
        self._router = RouterKeeper(
            self.endpoints,
            self.spec.router.peers,
            self.spec.router.config,
            sink=lambda: LogSink(self._run_path("router.log"), "router", self._console),
            event=self._event,
            env=self._router_env(),
            client_extra=self._client_extra,
        )
        self._save()

    def _run_path(self, name: str) -> Path:
        assert self.run_dir is not None
        return self.run_dir / name

    def _make_child_env(self) -> dict[str, str]:
        env = dict(os.environ)
        env["PYTHONUNBUFFERED"] = "1"
        env[ENDPOINT_ENV] = ",".join(self.endpoints)
        settings = dict(self._client_extra)
        if self.lease > 0:
            settings["transport/link/tx/lease"] = round(self.lease * 1000)
        if settings:
            path = self._run_path("zenoh-client.json5")
            write_private_file(path, config_text(settings, os.environ.get(CONFIG_ENV)))
            env[CONFIG_ENV] = str(path)
        if self.host:
            env[HOST_ENV] = self.host
        return env

    def _router_env(self) -> dict[str, str] | None:
        """The environment of a router we start: its security settings (passwords, ACL) go in
        a private file named by ``GRABBER_ZENOH_CONFIG``, not on its command line."""
        if not self._router_settings:
            return None
        path = self._run_path("zenoh-router.json5")
        write_private_file(path, config_text(self._router_settings, os.environ.get(CONFIG_ENV)))
        return {**os.environ, CONFIG_ENV: str(path)}

    def _install_signals(self) -> dict[int, Any]:
        def handler(signum: int, frame: FrameType | None) -> None:
            self.request_stop()

        previous: dict[int, Any] = {}
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            previous[sig] = signal.signal(sig, handler)
        return previous

    @staticmethod
    def _restore_signals(previous: dict[int, Any]) -> None:
        for sig, old in previous.items():
            signal.signal(sig, old)

    # ------------------------------------------------------------------- run

    def _run(self) -> int:
        assert self._router is not None
        where = ""
        if self.host:
            remote = ", ".join(f"{n} on {h}" for n, h in self.spec.remote.items()) or "none"
            where = f"; host {self.host} (elsewhere: {remote})"
        self._event(
            f"fleet {self.name}: {self.spec.path} (robot {self.spec.robot}), services "
            f"{', '.join(self.order)}; endpoint {', '.join(self.endpoints)}{where}; "
            f"run folder {self.run_dir}; supervisor pid {os.getpid()}"
        )
        try:
            self._start_zygote()
            self._router.ensure()
            self._save()
            self._session = open_client(self.endpoints, self._client_extra)
            self._check_name_free()
            self._declare()
            if not self._start_all():
                return 0
        except SupervisorError as exc:
            self.status = "failed"
            self._event(f"start-up failed: {exc}", echo=False)
            raise
        took = time.monotonic() - self._started
        self.status = "ready"
        self._event(f"fleet {self.name} ready in {took:.2f} s")
        self._save()
        while not self._stop_requested:
            self._tick(start_phase=False)
            self._wait(IDLE_TICK)
        return 0

    def _check_name_free(self) -> None:
        assert self._session is not None
        prefix = keys.fleet_prefix(self.name)
        live = sorted(
            str(r.ok.key_expr)[len(prefix) + 1 :]
            for r in self._session.liveliness().get(f"{prefix}/**", timeout=2.0)
            if r.ok is not None
        )
        if "_supervisor" in live or self._supervisor_token in live:
            raise FleetRunningError(
                f"another supervisor of fleet {self.name!r} is connected to the router at "
                f"{', '.join(self.endpoints)}; use another --name"
            )
        if self.host:  # the other hosts' supervisors and services are expected
            live = [n for n in live if n.split("/", 1)[0] in self.spec.services]
        if live:
            raise FleetRunningError(
                f"fleet {self.name!r} already has live services on the router at "
                f"{', '.join(self.endpoints)}: {', '.join(live)} (not started by this supervisor); "
                "stop them or use another --name"
            )

    def _declare(self) -> None:
        assert self._session is not None
        prefix = keys.fleet_prefix(self.name)
        live = self._session.liveliness()
        self._declared = [
            live.declare_subscriber(f"{prefix}/**", self._on_token, history=True),
            self._session.declare_queryable(self._state_key, self._on_query),
            live.declare_token(keys.liveliness_key(self.name, self._supervisor_token)),
        ]

    def _start_all(self) -> bool:
        """Start every service (in dependency order, without waiting: each service waits for
        its own dependencies) until all are ready; False if a stop was requested meanwhile."""
        while not self._stop_requested:
            self._tick(start_phase=True)
            if all(s.state == ServiceState.READY for s in self._services.values()):
                return True
            self._wait()
        return False

    def _wait(self, period: float = TICK) -> None:
        self._wake.wait(period)
        self._wake.clear()

    def _connected(self) -> bool:
        return self._session is not None and bool(self._session.info.routers_zid())

    # ------------------------------------------------------------ the loop

    def _tick(self, start_phase: bool) -> None:
        assert self._router is not None
        self._router.check(self._connected)
        self._check_zygote()
        now = time.monotonic()
        if start_phase:
            for name in self.order:
                svc = self._services[name]
                remote_ready = all(
                    self._dep_ready(svc, d) for d in svc.spec.depends if d in self.spec.remote
                )
                if svc.state == ServiceState.WAITING and remote_ready:
                    self._spawn(svc)
                elif svc.state == ServiceState.STARTING and not all(
                    self._dep_ready(svc, d) for d in svc.spec.depends
                ):
                    svc.clock_from = now  # its ready_timeout starts once its dependencies are
            now = time.monotonic()  # a first fork may have waited for the zygote's imports
        for svc in self._services.values():
            code = svc.proc.poll() if svc.proc is not None else None
            if svc.state == ServiceState.STARTING:
                self._check_starting(svc, code, now, start_phase)
            elif svc.state in (ServiceState.READY, ServiceState.STALE):
                if code is not None:
                    self._on_exit(svc, code)
                elif svc.state == ServiceState.READY and not self._token_still_live(svc.name):
                    self._set_state(svc, ServiceState.STALE, "process runs, liveliness token gone")
                elif svc.state == ServiceState.STALE and self._token_live(svc.name):
                    self._set_state(svc, ServiceState.READY, "liveliness token is back")
            elif svc.state == ServiceState.RESTARTING and now >= svc.next_start:
                self._spawn(svc)

    def _dep_ready(self, svc: _Service, dep: str) -> bool:
        """A local dependency is ready by its state; a remote one by its liveliness token."""
        if dep not in self.spec.remote:
            return self._services[dep].state == ServiceState.READY
        if self._token_live(dep):
            return True
        if (svc.name, dep) not in self._waiting_remote and svc.state == ServiceState.WAITING:
            self._waiting_remote.add((svc.name, dep))
            self._event(
                f"{svc.name}: waiting for {dep} on host {self.spec.remote[dep]} "
                f"(liveliness token {keys.liveliness_key(self.name, dep)})"
            )
        return False

    def _check_starting(
        self, svc: _Service, code: int | None, now: float, start_phase: bool
    ) -> None:
        assert svc.proc is not None
        seen = self._token_since(svc.name, svc.asked_at)
        if seen is not None:
            svc.ready_at = seen  # when its token came, though this loop may see it later
            again = f", restart {svc.restarts}" if svc.restarts else ""
            self._set_state(
                svc,
                ServiceState.READY,
                f"in {max(seen - svc.spawned_at, 0.0):.2f} s, pid {svc.proc.pid}{again}",
            )
        elif code is not None:
            if start_phase:
                self._collect(svc, code)
                raise ServiceStartError(
                    svc.name, f"exited ({describe_exit(code)}) before it was ready", svc.sink.tail()
                )
            self._on_exit(svc, code)
        elif now - svc.clock_from > svc.spec.ready_timeout:
            key = keys.liveliness_key(self.name, svc.name)
            reason = (
                f"did not become ready within {svc.spec.ready_timeout:g} s "
                f"(no liveliness token {key})"
            )
            if start_phase:
                raise ReadinessTimeoutError(svc.name, reason, svc.sink.tail())
            self._event(f"{svc.name} {reason}: stopping pid {svc.proc.pid}")
            self._on_exit(svc, stop_group(svc.proc, self.grace, lambda: self._hurry))

    def _spawn(self, svc: _Service) -> None:
        args = ["--fleet", self.name, "--fleet-file", self.spec.path, "--world", self.spec.world]
        for ep in self.endpoints:
            args += ["--connect", ep]
        args += svc.spec.args
        svc.asked_at = time.monotonic()  # a token from this moment on is the new process's
        proc = self._fork(svc, args)
        how = "forked by the zygote" if proc is not None else "python -m"
        if proc is None:
            proc = spawn([sys.executable, "-m", svc.spec.module, *args], self._child_env)
        svc.proc, svc.spawned_at = proc, time.monotonic()
        svc.clock_from = svc.spawned_at
        svc.create_time = create_time(proc.pid)
        svc.sink.write(f"--- pid {proc.pid} ({how}): {shlex.join(['-m', svc.spec.module, *args])}")
        svc.pump = threading.Thread(
            target=self._pump_then_wake,
            args=(proc.stdout, svc.sink),
            name=f"log-{svc.name}",
            daemon=True,
        )
        svc.pump.start()
        self._set_state(svc, ServiceState.STARTING, f"pid {proc.pid}")

    def _pump_then_wake(self, stream: Iterable[bytes], sink: LogSink) -> None:
        """Copy a service's output to its log; its end (the process exited) wakes the loop."""
        try:
            pump(stream, sink)
        finally:
            self._wake.set()

    # ------------------------------------------------------------ zygote

    def _start_zygote(self) -> None:
        """Start the zygote importing :mod:`services.runtime` (the bus, msgspec, Zenoh) and
        every local service's ``services.*`` module, in start order (others are imported by
        their child); it imports while the router starts, and each fork waits for its module."""
        if not self.use_zygote:
            return
        mains = [f"{self._services[n].spec.module}.__main__" for n in self.order]
        mains = [m for m in dict.fromkeys(mains) if m.startswith("services.")]
        modules = ["services.runtime", *mains]  # in start order: each forks once it has its own
        try:
            self._zygote = Zygote(modules, self._child_env)
        except OSError as exc:
            self._event(f"zygote did not start ({exc}); services start with python -m")
            return
        self._zygote_log = LogSink(self._run_path("zygote.log"), "zygote", self._console)
        self._zygote_pump = threading.Thread(
            target=pump,
            args=(self._zygote.proc.stdout, self._zygote_log),
            name="log-zygote",
            daemon=True,
        )
        self._zygote_pump.start()
        self._event(f"zygote pid {self._zygote.pid} importing {', '.join(modules)}")
        self._save()

    def _fork(self, svc: _Service, args: list[str]) -> ChildProcess | None:
        """``svc`` forked by the zygote, or None if there is none (any more): a zygote that
        died or cannot fork is stopped, said in the log, and not asked again."""
        zygote = self._zygote
        if zygote is None:
            return None
        try:
            proc = zygote.fork(svc.spec.module, args, self._child_env)
        except ZygoteError as exc:
            self._event(f"{exc}; services start with python -m from now on")
            self._zygote = None
            zygote.stop(self.grace)
            self._save()
            return None
        return proc

    def _check_zygote(self) -> None:
        """Say once how long the zygote's imports took."""
        zygote = self._zygote
        if zygote is not None and zygote.import_s is not None and not self._zygote_told:
            self._zygote_told = True
            self._event(f"zygote pid {zygote.pid} imported its modules in {zygote.import_s:.2f} s")

    def _collect(self, svc: _Service, code: int | None) -> None:
        """Reap a finished process: drain its output and note how it ended."""
        if svc.pump is not None:
            svc.pump.join(timeout=2.0)
            svc.pump = None
        svc.last_exit = code
        if svc.proc is not None:
            svc.sink.write(f"--- pid {svc.proc.pid} {describe_exit(code)}")

    def _on_exit(self, svc: _Service, code: int | None) -> None:
        self._collect(svc, code)
        now = time.monotonic()
        how = describe_exit(code)
        if self._stopping:
            self._set_state(svc, ServiceState.STOPPED, how)
            return
        if svc.ready_at is not None and now - svc.ready_at >= STABLE_AFTER:
            svc.restarts = 0
        svc.ready_at = None
        if svc.spec.restart == "never":
            self._set_state(svc, ServiceState.FAILED, f"{how}; restart = never")
        elif svc.restarts >= svc.spec.max_restarts:
            self._set_state(
                svc,
                ServiceState.FAILED,
                f"{how}; gave up after {svc.restarts} restart(s) (max_restarts "
                f"{svc.spec.max_restarts}); last lines: " + " / ".join(svc.sink.tail(5)),
            )
        else:
            svc.restarts += 1
            delay = min(BACKOFF_FIRST * 2 ** (svc.restarts - 1), BACKOFF_MAX)
            svc.next_start = now + delay
            self._set_state(
                svc,
                ServiceState.RESTARTING,
                f"{how}; restart {svc.restarts}/{svc.spec.max_restarts} in {delay:g} s",
            )

    # ------------------------------------------------------------- shutdown

    def _shutdown(self) -> None:
        self._stopping = True
        if self.status != "failed":
            self.status = "stopping"
        self._save()
        hurry: Callable[[], bool] = lambda: self._hurry  # noqa: E731
        for name in reversed(self.order):
            svc = self._services.get(name)
            if svc is None:
                continue
            if svc.proc is not None and svc.proc.returncode is None:
                self._event(f"stopping {name} (pid {svc.proc.pid})")
                self._collect(svc, stop_group(svc.proc, self.grace, hurry))
            elif svc.pump is not None:
                self._collect(svc, svc.proc.returncode if svc.proc else None)
            if svc.state != ServiceState.FAILED:
                self._set_state(svc, ServiceState.STOPPED)
        if self._zygote is not None:
            self._event(f"stopping the zygote (pid {self._zygote.pid})")
            self._zygote.stop(self.grace)
            self._zygote = None
        if self._router is not None:
            self._router.stop(self.grace, hurry)
        for obj in reversed(self._declared):
            obj.undeclare()
        self._declared.clear()
        if self._session is not None:
            self._session.close()
            self._session = None
        if self.status != "failed":
            self.status = "stopped"
        self._event(f"fleet {self.name} stopped")
        if self._zygote_pump is not None:
            self._zygote_pump.join(timeout=2.0)
        for sink in [*(s.sink for s in self._services.values()), self._zygote_log]:
            if sink is not None:
                sink.close()
        if self._console.broken is not None and self._sink is not None:
            self._sink.write(f"(stdout went away: {self._console.broken})")
        if self._sink is not None:
            self._sink.close()

    # ------------------------------------------------------------- state

    def _set_state(self, svc: _Service, state: ServiceState, detail: str = "") -> None:
        with self._lock:
            old, svc.state = svc.state, state
        if old == state:
            return
        self._event(f"{svc.name}: {old} -> {state}" + (f" ({detail})" if detail else ""))
        self._save()

    def _event(self, text: str, echo: bool = True) -> None:
        if self._sink is None:
            return
        if echo:
            self._sink.write(text)
        else:
            for line in text.splitlines():
                self._sink.write(line, echo=False)

    def _snapshot(self) -> dict[str, Any]:
        router = self._router
        with self._lock:
            services = {
                n: {
                    "state": str(s.state),
                    "pid": s.proc.pid if s.proc is not None else None,
                    "create_time": s.create_time,
                    "restarts": s.restarts,
                    "module": s.spec.module,
                }
                for n, s in self._services.items()
            }
        return {
            "fleet": self.name,
            "file": self.spec.path,
            "status": self.status,
            "pid": os.getpid(),
            "create_time": self._create_time,
            "started": self._started_wall,
            "run_dir": str(self.run_dir),
            "endpoints": self.endpoints,
            "host": self.host,
            "router": {
                "owned": bool(router and router.owned),
                "pid": router.pid if router is not None else None,
                "create_time": router.create_time if router is not None else None,
            },
            "services": services,
            "zygote": {
                "pid": self._zygote.pid if self._zygote is not None else None,
                "create_time": self._zygote.create_time if self._zygote is not None else None,
            },
        }

    def _save(self) -> None:
        write_state(self.name, self.root, self._snapshot())

    # ------------------------------------------------------ Zenoh callbacks

    def _on_token(self, sample: zenoh.Sample) -> None:
        rest = str(sample.key_expr)[len(keys.fleet_prefix(self.name)) + 1 :]
        if not rest or rest.startswith("_"):
            return
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._tokens[rest] = time.monotonic()
            else:
                self._tokens.pop(rest, None)
        self._wake.set()

    def _token_live(self, name: str) -> bool:
        with self._lock:
            return name in self._tokens

    def _token_still_live(self, name: str) -> bool:
        """Whether the token of ``name`` is live, asking the router when its DELETE was seen: a
        restarted service's predecessor's DELETE may arrive after the successor's PUT (same
        key), and must not turn the new process stale."""
        if self._token_live(name):
            return True
        assert self._session is not None
        key = keys.liveliness_key(self.name, name)
        replies = self._session.liveliness().get(key, timeout=TOKEN_CHECK_TIMEOUT)
        if not any(r.ok is not None for r in replies):
            return False
        with self._lock:
            self._tokens.setdefault(name, time.monotonic())
        return True

    def _token_since(self, name: str, since: float) -> float | None:
        """When [s, monotonic] the token of ``name`` came, if it came at ``since`` or later."""
        with self._lock:
            seen = self._tokens.get(name)
        return seen if seen is not None and seen >= since else None

    @property
    def _state_key(self) -> str:
        return keys.supervisor_key(self.name, f"{self.host}/state" if self.host else "state")

    def _on_query(self, query: zenoh.Query) -> None:
        snap = self._snapshot()
        body = {
            "fleet": snap["fleet"],
            "status": snap["status"],
            "services": {n: s["state"] for n, s in snap["services"].items()},
            "pid": snap["pid"],
            "run_dir": snap["run_dir"],
            "router": "own" if snap["router"]["owned"] else "shared",
            "file": snap["file"],
            "world": self.spec.world,
        }
        if self.host:
            body["host"] = self.host
        query.reply(
            self._state_key,
            json.dumps(body).encode(),
            encoding=zenoh.Encoding.APPLICATION_JSON,
        )

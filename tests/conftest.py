"""Shared test fixtures: a real Zenoh router on a free loopback port, service processes."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Protocol

import pytest
import zenoh

from objectgrabber.bus.session import open_client
from objectgrabber.bus.subscriber import Subscriber
from schemas import keys
from schemas.trajectory import JointState

ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_until(predicate: Callable[[], object], timeout: float, interval: float = 0.05) -> bool:
    """Poll ``predicate`` until true or ``timeout`` [s] passed; return its last value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return bool(predicate())


class Proc:
    """A child process in its own process group, stopped by PID at the end."""

    def __init__(self, args: list[str], env: dict[str, str], log: Path) -> None:
        self.log_path = log
        self._log = log.open("wb")
        self.popen = subprocess.Popen(
            args,
            env=env,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            cwd=ROOT,
        )

    @property
    def pid(self) -> int:
        return self.popen.pid

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def stop(self, timeout: float = 5.0) -> None:
        if self.popen.poll() is None:
            os.killpg(self.popen.pid, signal.SIGINT)
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait(timeout)
        self._log.close()


class Bus:
    """A router on a free port plus helpers to start service processes against it."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.env = {**os.environ, "GRABBER_ZENOH_CONNECT": self.endpoint}
        self.procs: list[Proc] = []
        self.router = self.spawn(
            [sys.executable, "-m", "objectgrabber.cli.main", "router", "--listen", self.endpoint],
            "router",
        )
        deadline = time.monotonic() + 10
        while True:
            try:
                open_client([self.endpoint]).close()
                break
            except Exception:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"router did not start:\n{self.router.log()}") from None
                time.sleep(0.05)
        self.session = open_client([self.endpoint])

    def spawn(self, args: list[str], name: str) -> Proc:
        proc = Proc(args, self.env, self.tmp / f"{name}.log")
        self.procs.append(proc)
        return proc

    def alive(self, key: str) -> bool:
        return any(r.ok is not None for r in self.session.liveliness().get(key, timeout=1.0))

    def service(self, module: str, fleet: str = "ur10", *extra: str, timeout: float = 30.0) -> Proc:
        """Start ``python -m module --fleet fleet`` and wait for its liveliness token."""
        name = module.rsplit(".", 1)[-1]
        proc = self.spawn(
            [sys.executable, "-m", module, "--fleet", fleet, "--connect", self.endpoint, *extra],
            f"{fleet}-{name}",
        )
        key = f"grabber/{fleet}/{name}"
        if not wait_until(lambda: self.alive(key) or proc.popen.poll() is not None, timeout):
            raise RuntimeError(f"{module} not ready in {timeout} s:\n{proc.log()}")
        if proc.popen.poll() is not None:
            raise RuntimeError(f"{module} exited with {proc.popen.returncode}:\n{proc.log()}")
        return proc

    def close(self) -> None:
        self.session.close()
        for proc in reversed(self.procs):
            proc.stop()


@pytest.fixture
def bus(tmp_path: Path) -> Iterator[Bus]:
    """A fresh router (function scope)."""
    b = Bus(tmp_path)
    yield b
    b.close()


@pytest.fixture(scope="module")
def module_bus(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Bus]:
    """A router shared by the tests of one module."""
    b = Bus(tmp_path_factory.mktemp("bus"))
    yield b
    b.close()


@pytest.fixture
def session(module_bus: Bus) -> zenoh.Session:
    return module_bus.session


class HasEnv(Protocol):
    """Anything with the environment its CLI calls need (a Bus, a FleetHandle)."""

    env: dict[str, str]


def run_cli(bus: HasEnv, *args: str, timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
    """Run ``grabber ARGS`` against the bus; bounded."""
    return subprocess.run(
        [sys.executable, "-m", "objectgrabber.cli.main", *args],
        env=bus.env,
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


class FleetHandle:
    """A running fleet (supervisor, router, every service) shared by the tests of a session."""

    def __init__(self, fleet: Any) -> None:
        self.fleet = fleet
        self.name: str = fleet.name
        self.endpoint: str = fleet.endpoint
        self.session = open_client([fleet.endpoint])
        self.env = {**os.environ, "GRABBER_ZENOH_CONNECT": fleet.endpoint}

    def close(self) -> None:
        self.session.close()
        self.fleet.stop()

    def reset_world(self, timeout: float = 10.0) -> None:
        """Reset the simulated world and wait until cart_move (and so every layer above it)
        sees the arm back at its waiting pose."""
        from objectgrabber.sdk import SimClient
        from objectgrabber.sdk.arm import ArmMotionCommander
        from robots.spec import load_robot

        SimClient(self.session, self.name).reset()
        arm = ArmMotionCommander(self.session, self.name)
        waiting = load_robot(self.name).arm.waiting_pose

        def at_waiting_pose() -> bool:
            return all(abs(q - w) < 1e-3 for q, w in zip(arm.get_q_data(), waiting, strict=True))

        assert wait_until(at_waiting_pose, timeout, interval=0.01), "cart_move missed the reset"


_FLEETS: dict[str, FleetHandle] = {}


def shared_fleet(name: str) -> FleetHandle:
    """The session's fleet ``name`` at ``--rate max``, started on first use."""
    if name not in _FLEETS:
        from compose.testing import Fleet

        fleet = Fleet(name, overrides={"executor.rate": "max"}, ready_timeout=120.0)
        fleet.start()
        _FLEETS[name] = FleetHandle(fleet)
    return _FLEETS[name]


@pytest.fixture(scope="session", autouse=True)
def _stop_shared_fleets() -> Iterator[None]:
    yield
    for handle in _FLEETS.values():
        handle.close()
    _FLEETS.clear()


def joint_states(
    session: zenoh.Session, fleet: str, callback: Callable[[JointState], None] | None = None
) -> Subscriber[JointState]:
    """The tests' one joint_states subscriber (typed; close it): ``.wait(timeout, until)`` for
    the next message, ``.latest`` for the last one, ``callback`` for every one."""
    return Subscriber(session, keys.service_key(fleet, keys.JOINT_STATES), JointState, callback)


def joints_after(sub: Subscriber[JointState], seconds: float, timeout: float = 10.0) -> JointState:
    """The first joint_states message ``seconds`` of simulated time after the next one."""
    start = sub.wait(timeout).stamp
    return sub.wait(timeout, until=lambda m: m.stamp >= start + seconds)


def latest_joints(bus: Bus, fleet: str, timeout: float = 5.0) -> JointState:
    """The next joint_states message of ``fleet`` (bounded wait)."""
    sub = joint_states(bus.session, fleet)
    try:
        return sub.wait(timeout)
    finally:
        sub.close()

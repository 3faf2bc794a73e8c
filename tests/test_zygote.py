"""The zygote (:mod:`compose.zygote`): services forked from one process that imported them.

A forked child's output, exit code and process group, directly through the client; then in a
real fleet: services are the zygote's children, a killed one is forked again, and a killed
zygote makes the supervisor fall back to ``python -m``. Every wait is bounded."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest
from test_supervisor import PARAMS_AND_FRAMES  # a fleet of two light services

from compose.errors import ZygoteError
from compose.process import group_alive, stop_group
from compose.testing import Fleet
from compose.zygote_client import LOST_EXIT, ForkedProcess, Zygote

TESTS = Path(__file__).resolve().parent
CHILD = "fleet_fixtures.zygote_child"


def _env() -> dict[str, str]:
    path = os.pathsep.join(p for p in (str(TESTS), os.environ.get("PYTHONPATH", "")) if p)
    return {**os.environ, "PYTHONPATH": path}


def _lines(proc: ForkedProcess) -> list[str]:
    assert proc.stdout is not None
    return [raw.decode().rstrip("\n") for raw in proc.stdout]


@pytest.fixture
def zygote() -> Iterator[Zygote]:
    z = Zygote([CHILD], _env())
    try:
        z.wait_ready(60.0)
        yield z
    finally:
        z.stop(2.0)


def test_a_forked_child_has_its_output_exit_code_and_own_session(zygote: Zygote) -> None:
    proc = zygote.fork(CHILD, ["--exit", "3"], {**_env(), "ZYGOTE_TEST": "env passed"})
    lines = _lines(proc)  # until EOF: the child closed its end
    assert proc.wait(10.0) == 3
    out = next(ln for ln in lines if ln.startswith("out "))
    assert out == f"out __main__ pid {proc.pid} pgid {proc.pid} sid {proc.pid}"
    assert "err env passed" in lines
    assert proc.poll() == 3


def test_a_forked_child_and_its_group_stop_by_signal(zygote: Zygote) -> None:
    proc = zygote.fork(CHILD, ["--hold"], _env())
    assert proc.stdout is not None
    line = ""
    while not line.startswith("grandchild"):
        line = proc.stdout.readline().decode()
        assert line, "the child ended before it started its grandchild"
    grandchild = int(line.split()[1])
    assert psutil.Process(proc.pid).ppid() == zygote.pid
    assert os.getpgid(grandchild) == proc.pid  # in the child's group
    assert stop_group(proc, grace=2.0) == 0  # SIGINT to the group: the child exits cleanly
    assert not group_alive(proc.pid)


def test_a_bad_request_gets_an_error_and_the_zygote_keeps_forking(zygote: Zygote) -> None:
    with pytest.raises(ZygoteError, match="KeyError: 'argv'"):
        zygote._request({"module": CHILD, "env": {}})  # no argv
    proc = zygote.fork(CHILD, ["--exit", "0"], _env())
    assert proc.wait(10.0) == 0


def test_a_child_of_a_dead_zygote_is_lost_and_fork_refuses(zygote: Zygote) -> None:
    proc = zygote.fork(CHILD, ["--hold"], _env())
    assert proc.stdout is not None
    proc.stdout.readline()
    os.kill(zygote.pid, signal.SIGKILL)
    assert proc.wait(10.0) == LOST_EXIT  # it got SIGTERM (parent-death signal) and ended
    with pytest.raises(ZygoteError):
        zygote.fork(CHILD, ["--exit", "0"], _env())


def test_a_module_that_does_not_import_fails_the_zygote() -> None:
    z = Zygote(["fleet_fixtures.no_such_module.__main__"], _env())
    try:
        with pytest.raises(ZygoteError, match=r"importing fleet_fixtures\.no_such_module"):
            z.fork("fleet_fixtures.no_such_module", [], _env())  # waits for its import
        assert not z.alive
    finally:
        z.stop(2.0)


def test_a_fleet_forks_restarts_and_falls_back_to_python_m(tmp_path: Path) -> None:
    path = tmp_path / "zyg.toml"
    path.write_text(PARAMS_AND_FRAMES.replace('name = "pf"', 'name = "zyg"'))
    with Fleet(str(path), run_dir=tmp_path / "runs") as fleet:
        zygote = fleet.zygote_pid
        assert zygote is not None
        old = fleet.pids()
        assert all(psutil.Process(p).ppid() == zygote for p in old.values())
        os.kill(old["frames"], signal.SIGKILL)
        fleet.wait_state("frames", "restarting", 5.0)
        fleet.wait_state("frames", "ready", 15.0)
        again = fleet.pids()["frames"]
        assert again != old["frames"] and psutil.Process(again).ppid() == zygote
        assert "killed by SIGKILL" in fleet.log("frames")
        assert fleet.log("frames").count("(forked by the zygote)") == 2
        # the zygote dies: its children get SIGTERM, and come back as python -m
        os.kill(zygote, signal.SIGKILL)
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            pids = fleet.pids()
            if fleet.states() == {"params": "ready", "frames": "ready"} and all(
                pids[n] != p for n, p in {**old, "frames": again}.items()
            ):
                break
            time.sleep(0.05)
        pids = fleet.pids()
        assert fleet.states() == {"params": "ready", "frames": "ready"}
        assert all(psutil.Process(p).ppid() == fleet.supervisor_pid for p in pids.values())
        assert "services start with python -m from now on" in fleet.log("supervisor")
        assert "(python -m)" in fleet.log("params")
        assert fleet.zygote_pid is None

"""The supervisor (``grabber up`` / ``down`` / ``logs``) at process level: a real router on a
free loopback port, real service processes, every wait bounded, every PID checked at the end."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import pytest

from compose.errors import OverrideError
from compose.fleet import load_fleet
from compose.logs import read_merged
from compose.overrides import apply_overrides, apply_to_args, parse_override
from compose.process import pid_alive
from compose.runfolder import latest_run, new_run, runs
from compose.testing import Fleet, free_endpoint

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
FIXTURE = "fleet_fixtures.dummy_service"
CLI = (sys.executable, "-m", "objectgrabber.cli.main")

PARAMS_AND_FRAMES = """\
name = "pf"
robot = "ur10"
[params]
gripper_id = 1
[services.params]
module = "services.params"
[services.frames]
module = "services.frames"
"""


def fixture_env(run_root: Path) -> dict[str, str]:
    """Environment for CLI runs: test-only services importable, run folder in the tmp dir."""
    path = os.pathsep.join(p for p in (str(TESTS), os.environ.get("PYTHONPATH", "")) if p)
    return {**os.environ, "PYTHONPATH": path, "GRABBER_RUN_DIR": str(run_root)}


def write_fleet(tmp: Path, name: str, services: dict[str, dict[str, Any]]) -> Path:
    """A fleet file of dummy services; each entry: args, depends, ready_timeout, ..."""
    lines = [f'name = "{name}"', 'robot = "ur10"']
    for svc, opts in services.items():
        lines.append(f"[services.{svc}]")
        lines.append(f'module = "{FIXTURE}"')
        lines.append(f"args = {json.dumps(['--name', svc, *opts.pop('args', [])])}")
        lines += [f"{k} = {json.dumps(v)}" for k, v in opts.items()]
    path = tmp / f"{name}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def pf(tmp_path: Path) -> Path:
    path = tmp_path / "pf.toml"
    path.write_text(PARAMS_AND_FRAMES)
    return path


def grabber(
    *args: str, env: dict[str, str], timeout: float = 20.0
) -> subprocess.CompletedProcess[str]:
    """Run the CLI; bounded."""
    return subprocess.run(
        [*CLI, *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


def wait_gone(pids: Iterable[int], timeout: float = 5.0) -> list[int]:
    """Poll until none of ``pids`` runs; those still running after ``timeout``."""
    pids = list(pids)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not any(pid_alive(p) for p in pids):
            return []
        time.sleep(0.02)
    return [p for p in pids if pid_alive(p)]


def wait_until(predicate: Callable[[], bool], timeout: float) -> bool:
    """Poll ``predicate`` until true or ``timeout`` [s] passed."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


def pids_in_log(text: str) -> set[int]:
    return {int(m) for m in re.findall(r"pid (\d+)", text)}


# ------------------------------------------------------------------ unit level


def test_set_replaces_or_appends_an_option() -> None:
    assert apply_to_args(["--rate", "realtime"], "rate", "max") == ["--rate", "max"]
    assert apply_to_args(["--rate=realtime", "-v"], "rate", "max") == ["--rate=max", "-v"]
    assert apply_to_args(["--x", "1"], "rate", "max") == ["--x", "1", "--rate", "max"]
    assert apply_to_args(["--real-time", "1"], "real_time", "0") == ["--real-time", "0"]
    assert apply_to_args(["--flag", "--y", "2"], "flag", "v") == ["--flag", "v", "--y", "2"]
    assert apply_to_args([], "headless", None) == ["--headless"]
    assert parse_override("executor.rate=max").value == "max"
    for bad in ("executor", "executor.=1", ".rate=1"):
        with pytest.raises(OverrideError, match=r"SERVICE\.OPTION=VALUE"):
            parse_override(bad)


def test_set_on_an_unknown_service_lists_the_services(pf: Path) -> None:
    spec = load_fleet(str(pf))
    assert apply_overrides(spec, ["frames.log-level=DEBUG"]).services["frames"].args == [
        "--log-level",
        "DEBUG",
    ]
    assert spec.services["frames"].args == []  # the loaded spec is left alone
    with pytest.raises(OverrideError, match=r"no service 'executor'; its services: params, frames"):
        apply_overrides(spec, ["executor.rate=max"])


def test_run_folders_latest_link_and_pruning(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("compose.runfolder.KEEP_RUNS", 2)
    made = [new_run("f", tmp_path) for _ in range(3)]
    assert latest_run("f", tmp_path) == made[-1]
    assert runs("f", tmp_path) == made[1:]


def test_logs_merge_in_time_order(tmp_path: Path) -> None:
    (tmp_path / "a.log").write_text(
        "2026-01-01T10:00:00.000+00:00 a1\n2026-01-01T10:00:02.000+00:00 a2\n"
    )
    (tmp_path / "b.log").write_text("2026-01-01T10:00:01.000+00:00 b1\npartial")
    files = {"a": tmp_path / "a.log", "b": tmp_path / "b.log"}
    lines, offsets = read_merged(files)
    assert [ln.text for ln in lines] == ["a1", "b1", "a2"]
    assert offsets["b"] == len("2026-01-01T10:00:01.000+00:00 b1\n")  # not the partial line
    assert [ln.text for ln in read_merged(files, 1)[0]] == ["a2"]


# ------------------------------------------------------------- process level


def test_start_at_once_ready_in_dependency_order_then_clean_shutdown(tmp_path: Path) -> None:
    path = write_fleet(
        tmp_path,
        "chain",
        {
            "c": {"depends": ["b"]},
            "b": {"depends": ["a"], "args": ["--ready-after", "0.3"]},
            "a": {"args": ["--ready-after", "0.3"]},
        },
    )
    with Fleet(str(path), run_dir=tmp_path / "runs", env=fixture_env(tmp_path)) as fleet:
        assert fleet.states() == {"a": "ready", "b": "ready", "c": "ready"}
        assert fleet.router_pid is not None  # nothing answered on the free port: it started one
        every = fleet.all_pids()
        assert len(every) == 6  # supervisor, router, zygote, a, b, c
    log = fleet.log("supervisor")
    events = [ln.split(" ", 1)[1] for ln in log.splitlines() if "->" in ln]
    # every service is started before the first is ready (each loads while the others do) ...
    starts = [e.split(" (")[0] for e in events if "-> starting" in e]
    assert starts == ["a: waiting -> starting", "b: waiting -> starting", "c: waiting -> starting"]
    first_ready = next(i for i, e in enumerate(events) if "-> ready" in e)
    assert all(i < first_ready for i, e in enumerate(events) if "-> starting" in e)
    # ... and each is ready only once what it depends on is (it waits for their tokens)
    readies = [e.split(":")[0] for e in events if "starting -> ready" in e]
    assert readies == ["a", "b", "c"]
    stops = [e.split(" (")[0] for e in events if "-> stopped" in e]
    assert stops == ["c: ready -> stopped", "b: ready -> stopped", "a: ready -> stopped"]
    assert wait_gone(every, 0.5) == []


@pytest.mark.parametrize(
    ("args", "reason"),
    [
        (
            ["--never-ready"],
            r"did not become ready within 1 s \(no liveliness token grabber/t/slow\)",
        ),
        (
            ["--never-ready", "--crash-after", "0.1", "--exit-code", "7"],
            r"exited \(exit code 7\) before it was ready",
        ),
    ],
)
def test_a_service_that_never_gets_ready_stops_the_fleet(
    tmp_path: Path, args: list[str], reason: str
) -> None:
    path = write_fleet(
        tmp_path, "t", {"ok": {}, "slow": {"depends": ["ok"], "args": args, "ready_timeout": 1.0}}
    )
    env = fixture_env(tmp_path)
    start = time.monotonic()
    done = grabber("up", str(path), "--connect", free_endpoint(), env=env)
    assert done.returncode == 1, done.stderr
    assert time.monotonic() - start < 15
    assert re.search(rf"service 'slow' {reason}; its last log lines:", done.stderr), done.stderr
    assert "| slow warming up 2" in done.stderr
    run = latest_run("t", tmp_path)
    assert run is not None
    started = pids_in_log((run / "supervisor.log").read_text())
    assert len(started) == 5  # supervisor, router, zygote, ok, slow
    assert wait_gone(started, 2.0) == []


def test_a_killed_service_is_restarted(pf: Path, tmp_path: Path) -> None:
    with Fleet(str(pf), run_dir=tmp_path / "runs") as fleet:
        old = fleet.pids()["frames"]
        t0 = time.monotonic()
        os.kill(old, signal.SIGKILL)
        fleet.wait_state("frames", "restarting", 2.0)
        fleet.wait_state("frames", "ready", 10.0)
        took = time.monotonic() - t0
        new = fleet.pids()["frames"]
        assert new != old and pid_alive(new)
        listed = grabber("list", "pf", "--json", "--connect", fleet.endpoint, env=fleet.env)
        assert json.loads(listed.stdout) == {"pf": {"frames": "ready", "params": "ready"}}
        assert "killed by SIGKILL" in fleet.log("frames")
        assert fleet.state_file()["services"]["frames"]["restarts"] == 1
    print(f"restart after kill -9: {took:.2f} s")
    assert took < 5


def test_the_restart_cap_marks_a_service_failed(tmp_path: Path) -> None:
    path = write_fleet(
        tmp_path, "cap", {"crasher": {"args": ["--crash-after", "0.2"], "max_restarts": 2}}
    )
    with Fleet(str(path), run_dir=tmp_path / "runs", env=fixture_env(tmp_path)) as fleet:
        fleet.wait_state("crasher", "failed", 15.0)
        assert fleet.state_file()["services"]["crasher"]["restarts"] == 2
        assert "gave up after 2 restart(s)" in fleet.log("supervisor")
        assert fleet.log("crasher").count("crashing with exit code 1") == 3
        listed = grabber("list", "cap", "--json", "--connect", fleet.endpoint, env=fleet.env)
        assert json.loads(listed.stdout) == {"cap": {"crasher": "failed"}}


def test_a_running_fleet_says_its_file_and_world(pf: Path, tmp_path: Path) -> None:
    """What `grabber view` of a renamed fleet needs: its supervisor names the file and world."""
    from objectgrabber.bus.session import open_client
    from objectgrabber.fleet_status import started_with

    with Fleet(str(pf), name="pfrenamed", run_dir=tmp_path / "runs") as fleet:
        session = open_client([fleet.endpoint])
        try:
            assert started_with(session, "pfrenamed") == (str(pf), load_fleet(str(pf)).world)
            assert started_with(session, "nosuchfleet", timeout=0.5) is None
        finally:
            session.close()


def test_a_frozen_service_turns_stale_then_ready(pf: Path, tmp_path: Path) -> None:
    with Fleet(str(pf), run_dir=tmp_path / "runs", lease=1.0) as fleet:
        pid = fleet.pids()["params"]
        os.kill(pid, signal.SIGSTOP)
        try:
            took = fleet.wait_state("params", "stale", 5.0)
        finally:
            os.kill(pid, signal.SIGCONT)
        fleet.wait_state("params", "ready", 10.0)
        assert fleet.pids()["params"] == pid  # not restarted: it was alive all along
    assert 0.5 < took < 4.0


def test_two_fleets_share_one_router_and_stop_separately(pf: Path, tmp_path: Path) -> None:
    root = tmp_path / "runs"
    endpoint = free_endpoint()
    with Fleet(str(pf), name="a", endpoint=endpoint, run_dir=root) as a:
        router = a.router_pid
        assert router is not None
        b = Fleet(str(pf), name="b", endpoint=endpoint, run_dir=root).start()
        try:
            assert b.router_pid is None
            assert "using the router already running" in b.log("supervisor")
            b_pids = b.all_pids()
            down = grabber("down", "b", env=a.env)
            assert down.returncode == 0, down.stderr
            assert "fleet b stopped" in down.stdout
            assert wait_gone(b_pids, 2.0) == []
            assert b.proc is not None and b.proc.wait(5.0) == 0
        finally:
            b.stop()
        assert all(pid_alive(p) for p in a.all_pids())
        assert a.states() == {"params": "ready", "frames": "ready"}
        listed = grabber("list", "--json", "--connect", endpoint, env=a.env)
        assert json.loads(listed.stdout) == {"a": {"frames": "ready", "params": "ready"}}
        a_pids = a.all_pids()
    assert wait_gone([*a_pids, router], 2.0) == []


def test_a_fleet_takes_over_when_the_router_it_used_goes_away(pf: Path, tmp_path: Path) -> None:
    root = tmp_path / "runs"
    endpoint = free_endpoint()
    a = Fleet(str(pf), name="owner", endpoint=endpoint, run_dir=root).start()
    with Fleet(str(pf), name="user", endpoint=endpoint, run_dir=root) as b:
        a.stop()  # its router goes with it
        deadline = time.monotonic() + 10
        while b.router_pid is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert b.router_pid is not None, b.log("supervisor")
        b.wait_state("frames", "ready", 10.0)
        listed = grabber("list", "user", "--json", "--connect", endpoint, env=b.env)
        assert json.loads(listed.stdout) == {"user": {"frames": "ready", "params": "ready"}}


def test_up_list_logs_down_from_the_command_line(pf: Path, tmp_path: Path) -> None:
    env = fixture_env(tmp_path)
    endpoint = free_endpoint()
    up = subprocess.Popen(
        [*CLI, "up", str(pf), "--name", "ur10", "--connect", endpoint],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=ROOT,
    )
    follower: subprocess.Popen[str] | None = None
    try:
        deadline = time.monotonic() + 20
        listed: dict[str, Any] = {}
        while time.monotonic() < deadline and listed != {
            "ur10": {"frames": "ready", "params": "ready"}
        }:
            out = grabber("list", "ur10", "--json", "--connect", endpoint, env=env)
            listed = json.loads(out.stdout) if out.returncode == 0 else {}
            time.sleep(0.1)
        assert listed == {"ur10": {"frames": "ready", "params": "ready"}}
        state = json.loads((tmp_path / "ur10" / "supervisor.json").read_text())
        pids = [state["pid"], state["router"]["pid"]] + [
            s["pid"] for s in state["services"].values()
        ]

        logs = grabber("logs", "ur10", "frames", env=env)
        assert logs.returncode == 0
        assert re.search(
            r"^\d\d:\d\d:\d\d\.\d{3} frames \| .*frames ready on fleet ur10$", logs.stdout, re.M
        ), logs.stdout
        assert len(grabber("logs", "ur10", "--lines", "3", env=env).stdout.splitlines()) == 3
        every = grabber("logs", "ur10", env=env).stdout
        assert " supervisor | fleet ur10 ready in " in every and " params     | " in every
        missing = grabber("logs", "ur10", "nosuch", env=env)
        assert missing.returncode == 2 and "frames, params" in missing.stderr

        follower = subprocess.Popen(
            [*CLI, "logs", "ur10", "supervisor", "-f"],
            env=env, stdout=subprocess.PIPE, text=True, cwd=ROOT,
        )  # fmt: skip
        followed: list[str] = []
        reader = threading.Thread(target=lambda: followed.extend(follower.stdout or []))
        reader.start()
        assert wait_until(lambda: any("fleet ur10 ready" in ln for ln in followed), 10.0)
        down = grabber("down", "ur10", env=env)
        assert down.returncode == 0, down.stderr
        assert up.wait(10) == 0
        assert wait_gone(pids, 2.0) == []
        assert wait_until(lambda: any("fleet ur10 stopped" in ln for ln in followed), 5.0)
        assert followed[-1].rstrip().endswith("supervisor | fleet ur10 stopped")
        follower.terminate()
        assert follower.wait(5) == 0
        reader.join(5)
        again = grabber("down", "ur10", env=env)
        assert again.returncode == 3 and "not up" in again.stderr
    finally:
        for proc in (up, follower):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait(5)


def test_set_overrides_a_service_argument(tmp_path: Path) -> None:
    path = write_fleet(tmp_path, "s", {"svc": {"args": ["--mode", "slow"]}})
    env = fixture_env(tmp_path)
    with Fleet(
        str(path),
        run_dir=tmp_path / "runs",
        env=env,
        overrides={"svc.mode": "fast", "svc.level": 3},
    ) as fleet:
        assert "svc extra: --mode fast --level 3" in fleet.log("svc")
    bad = grabber("up", str(path), "--set", "nope.x=1", env=env)
    assert bad.returncode == 2
    assert "no service 'nope'; its services: svc" in bad.stderr


def test_same_fleet_name_twice_is_refused(pf: Path, tmp_path: Path) -> None:
    with Fleet(str(pf), run_dir=tmp_path / "runs") as fleet:
        again = grabber("up", str(pf), "--connect", free_endpoint(), env=fleet.env)
        assert again.returncode == 1 and "already up here" in again.stderr
        other_root = {**fleet.env, "GRABBER_RUN_DIR": str(tmp_path / "elsewhere")}
        same_bus = grabber("up", str(pf), "--connect", fleet.endpoint, env=other_root)
        assert same_bus.returncode == 1 and "another supervisor of fleet 'pf'" in same_bus.stderr


def test_a_second_fleet_of_the_same_name_never_stops_the_first(pf: Path, tmp_path: Path) -> None:
    """A second start of the same fleet (as a demo beside ``grabber up`` used to be) fails to
    start and stops what it started only: the running fleet's processes live on."""
    from compose.testing import FleetStartError

    with Fleet(str(pf), run_dir=tmp_path / "runs") as fleet:
        pids = list(fleet.pids().values())
        second = Fleet(str(pf), run_dir=tmp_path / "runs", endpoint=fleet.endpoint)
        assert second.state_file() == {}  # not its supervisor's file
        with pytest.raises(FleetStartError):
            second.start()
        assert all(pid_alive(pid) for pid in pids), fleet.states()
        assert set(fleet.states().values()) == {"ready"}


def test_the_demo_runs_under_its_own_name() -> None:
    from objectgrabber.demo import demo_name

    assert demo_name("ur10") == "ur10-demo" and demo_name("baxter") == "baxter-demo"


def test_no_child_outlives_a_supervisor_killed_with_sigkill(pf: Path, tmp_path: Path) -> None:
    fleet = Fleet(str(pf), run_dir=tmp_path / "runs").start()
    try:
        every = fleet.all_pids()
        assert len(every) == 5  # supervisor, router, zygote, params, frames
        assert fleet.supervisor_pid is not None
        os.kill(fleet.supervisor_pid, signal.SIGKILL)
        assert wait_gone(every, 5.0) == []
        down = grabber("down", "pf", env=fleet.env)  # cleans up the state it left behind
        assert down.returncode == 0 and "already gone" in down.stdout
    finally:
        fleet.stop()


_STUCK_ON_STOP = """
import sys, time
from objectgrabber.bus.shutdown import install_stop_signals
install_stop_signals("stuck", lambda: print("stop asked", flush=True), grace=0.5)
print("ready", flush=True)
time.sleep(float(sys.argv[1]))  # a main thread that does not stop when asked
"""


@contextlib.contextmanager
def _stuck_process(
    stuck_for: float, on_stop: str = 'print("stop asked", flush=True)'
) -> Iterator[subprocess.Popen[str]]:
    """A ready process running ``_STUCK_ON_STOP``, stdout and stderr on separate pipes."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            _STUCK_ON_STOP.replace('print("stop asked", flush=True)', on_stop),
            str(stuck_for),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)


@pytest.mark.parametrize("stuck_for, code", [(30.0, 1), (0.1, 0)])
def test_a_process_that_does_not_stop_is_ended_after_its_grace(stuck_for: float, code: int) -> None:
    """SIGTERM asks for a clean stop; a process still running after the grace ends itself with
    exit code 1 and says why (so nothing outlives a killed supervisor); one that stops in time
    exits normally."""
    with _stuck_process(stuck_for) as proc:
        started = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
        assert proc.returncode == code
        if code:
            assert "stop asked" in out
            assert "still running 0.5 s after the stop signal" in err
            assert 0.4 < time.monotonic() - started < 5.0


def test_a_stuck_process_whose_log_reader_died_still_ends() -> None:
    """A SIGKILLed supervisor leaves its children's output pipes without a reader: the
    watchdog's last words then fail with EPIPE, and the process must still end."""
    with _stuck_process(30.0, on_stop="None") as proc:
        assert proc.stdout is not None and proc.stderr is not None
        proc.stdout.close()  # the reader is gone: every later write gets EPIPE
        proc.stderr.close()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 1

"""Load: a flood of manip_query requests from four processes, and a hundred goals sent to a busy
object_grabber. Bounded in count and time; the session's shared UR10 fleet serves the module.

* Four client processes send 1,000 manip_query requests each, one after another and as fast as
  they can: every request is answered (p50 / p99 printed); then all 4,000 at once: none lost.
* One hundred goals sent to an object_grabber that is grabbing: every one is rejected ``busy``
  and the running grab finishes normally (the block really is lifted).
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import pytest
from conftest import ROOT, FleetHandle, shared_fleet
from reliability_helpers import BLOCK_START, PICK

from objectgrabber.bus.action import ActionClient
from objectgrabber.bus.errors import GoalRejectedError
from objectgrabber.sdk import SimClient
from objectgrabber.sdk.gripper import GripperClient
from objectgrabber.sdk.manip_query import ManipQueryClient
from schemas.codes import ActionCode, GoalStatus
from schemas.object_grabber import ObjectGrabberFeedback, ObjectGrabberGoal, ObjectGrabberResult

pytestmark = pytest.mark.slow

CLIENTS = 4
REQUESTS = 1000
#: Bound of one client process's run [s] (1,000 requests take about a second here).
CLIENT_TIMEOUT = 120.0
GOALS = 100


@pytest.fixture(scope="module")
def fleet() -> FleetHandle:
    return shared_fleet("ur10")


@pytest.fixture
def report(request: pytest.FixtureRequest) -> Iterator[list[str]]:
    """Lines printed after the test, past pytest's capture."""
    lines: list[str] = []
    yield lines
    capture = request.config.pluginmanager.getplugin("capturemanager")
    with capture.global_and_fixture_disabled():
        print("\n" + "\n".join(lines))


def run_clients(fleet: FleetHandle, mode: str) -> list[dict[str, Any]]:
    """CLIENTS processes of tests/reliability_load_client.py at once; their outcomes."""
    argv = [sys.executable, str(ROOT / "tests" / "reliability_load_client.py")]
    procs = [
        subprocess.Popen(
            [*argv, fleet.endpoint, fleet.name, str(REQUESTS), mode],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=ROOT,
        )
        for _ in range(CLIENTS)
    ]
    outcomes = []
    try:
        for proc in procs:
            out, err = proc.communicate(timeout=CLIENT_TIMEOUT)
            assert proc.returncode == 0, err
            outcomes.append(json.loads(out.strip().splitlines()[-1]))
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait(5)
    return outcomes


def percentiles(latencies: list[float]) -> tuple[float, float]:
    """(p50, p99) [ms]."""
    cuts = statistics.quantiles(latencies, n=100, method="inclusive")
    return cuts[49], cuts[98]


@pytest.mark.parametrize("mode", ["seq", "burst"])
def test_four_clients_flood_manip_query(fleet: FleetHandle, mode: str, report: list[str]) -> None:
    """Every one of 4 × 1,000 requests answered, none lost; p50 / p99 reported."""
    outcomes = run_clients(fleet, mode)
    for outcome in outcomes:
        assert outcome["answered"] == REQUESTS, outcome["errors"]
        assert outcome["lost"] == 0 and not outcome["errors"], outcome["errors"]
    latencies = [ms for o in outcomes for ms in o["latencies_ms"]]
    assert len(latencies) == CLIENTS * REQUESTS
    p50, p99 = percentiles(latencies)
    slowest = max(o["seconds"] for o in outcomes)
    rate = CLIENTS * REQUESTS / slowest
    how = "one at a time per client" if mode == "seq" else "all sent at once"
    report.append(
        f"load: manip_query, {CLIENTS} clients x {REQUESTS} ({how}): all answered; "
        f"p50 {p50:.2f} ms, p99 {p99:.2f} ms, {rate:.0f} requests/s"
    )
    # the service is still there and quick afterwards
    assert run_one_more(fleet) < 1.0


def run_one_more(fleet: FleetHandle) -> float:
    """One more query's round trip [s]."""
    start = time.monotonic()
    assert ManipQueryClient(fleet.session, fleet.name).grasp_strategies(1000, 1)
    return time.monotonic() - start


def test_a_busy_grabber_rejects_a_hundred_goals(fleet: FleetHandle, report: list[str]) -> None:
    """100 goals from 4 threads while a slow grab runs: all ``busy``; the grab succeeds."""
    sim = SimClient(fleet.session, fleet.name)
    sim.reset()
    client: ActionClient[ObjectGrabberGoal, ObjectGrabberResult] = ActionClient(
        fleet.session,
        f"grabber/{fleet.name}/object_grabber",
        ObjectGrabberResult,
        ObjectGrabberFeedback,
    )
    moving = threading.Event()
    grab = client.send_goal(
        ObjectGrabberGoal(ActionCode.GRAB_OBJECT, 1000, PICK, speed_factor=0.1),
        lambda fb: moving.set() if fb.stage == "approach" else None,
    )
    try:
        assert moving.wait(60)
        others = [
            ObjectGrabberGoal(ActionCode.TEST_CODE),
            ObjectGrabberGoal(ActionCode.GRAB_OBJECT, 1000, PICK),
            ObjectGrabberGoal(ActionCode.MOVE_TO_WAITING_POSE),
        ]

        def send(i: int) -> str:
            try:
                client.send_goal(others[i % len(others)], timeout=10.0)
            except GoalRejectedError as exc:
                return exc.reason
            return "accepted"

        start = time.monotonic()
        with ThreadPoolExecutor(4) as pool:
            reasons = list(pool.map(send, range(GOALS)))
        took = time.monotonic() - start
        assert reasons == ["busy"] * GOALS, {r: reasons.count(r) for r in set(reasons)}
        outcome = grab.result(timeout=120)
    finally:
        client.cancel("")  # never leave a goal running on the shared fleet
    assert outcome.status == GoalStatus.SUCCEEDED, outcome.result
    assert GripperClient(fleet.session, fleet.name).holding()
    assert sim.get_model_state("toy_block").position.z > BLOCK_START[2] + 0.08
    report.append(
        f"load: {GOALS} goals to a busy object_grabber in {took:.3f} s: all rejected busy; "
        f"the running grab succeeded ({outcome.result.message})"
    )
    sim.reset()

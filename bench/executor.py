"""Executor benchmark, through real fleets at ``--rate max`` (or another ``--rate``):

* query latency: ``sim/get_model_state`` round trips, back to back, while the fleet runs the
  example's pick-and-place a few times (the simulation thread stepping flat out), against the
  same query to the same fleet at rest, measured in the same run; and, alternating with it in
  blocks, the same round trip to a service that does nothing (``bench/_bus_server.py``, in a
  process of its own on the fleet's router): the transport's floor under the same load at the
  same moments, which no executor could go below;
* idle CPU: each process of the fleet over a window with no goals [% of one core], beside a bare
  process that only holds a Zenoh session open, measured in the same window.

    python bench/executor.py [--robots ur10 baxter] [--n 500] [--idle 30] [--rate max]
                             [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from compose.testing import Fleet  # noqa: E402
from examples.object_grabber_client import PICK, PLACE  # noqa: E402
from objectgrabber.bus.service import ServiceClient  # noqa: E402
from objectgrabber.bus.session import open_client  # noqa: E402
from objectgrabber.demo import SimClock  # noqa: E402
from objectgrabber.sdk import ObjectGrabber, SimClient  # noqa: E402
from schemas.frames import FrameRequest  # noqa: E402
from schemas.geometry import TransformStamped  # noqa: E402

#: Goals printed beside the figures.
LATENCY_P99_GOAL_MS = 5.0
IDLE_GOAL_PERCENT = {"ur10": 3.0, "baxter": None}

#: A process that holds a Zenoh session open and does nothing: the idle floor.
BARE_SESSION = """
import sys, time
from objectgrabber.bus.session import open_client
session = open_client([sys.argv[1]])
print("ready", flush=True)
time.sleep(float(sys.argv[2]))
session.close()
"""

CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` [s] (/proc/PID/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


#: Queries to one service before the benchmark turns to the other (executor, floor).
BLOCK = 5


def latencies(sim: SimClient, n: int) -> list[float]:
    """``n`` back-to-back ``get_model_state`` round trips [s]."""
    out = []
    for _ in range(n):
        t = time.perf_counter()
        sim.get_model_state("toy_block")
        out.append(time.perf_counter() - t)
    return out


def floor_latencies(floor: ServiceClient[TransformStamped], n: int) -> list[float]:
    """``n`` back-to-back round trips to the service that does nothing [s]."""
    request = FrameRequest("world", "system_ref_frame")
    out = []
    for _ in range(n):
        t = time.perf_counter()
        floor.call(request)
        out.append(time.perf_counter() - t)
    return out


def start_floor_service(endpoint: str) -> subprocess.Popen[str]:
    """The service that does nothing, in a process of its own on ``endpoint``'s router."""
    server = subprocess.Popen(
        [sys.executable, str(ROOT / "bench" / "_bus_server.py"), endpoint, "600"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert server.stdout is not None
    line = server.stdout.readline().strip()
    if line != "ready":
        server.kill()
        raise RuntimeError(f"bench/_bus_server.py did not start (said {line!r})")
    return server


def summary(samples: list[float]) -> dict[str, float]:
    arr = np.array(samples) * 1e3
    return {
        "median_ms": float(np.median(arr)),
        "p99_ms": float(np.percentile(arr, 99)),
        "max_ms": float(arr.max()),
        "count": len(samples),
    }


def query_latency(fleet: Fleet, n: int, cycles: int) -> dict[str, Any]:
    """Latency at rest (``n`` queries), then back to back during ``cycles`` pick-and-places at
    ``--rate max``, and the simulation speed [simulated s / wall s] of those pick-and-places."""
    server = start_floor_service(fleet.endpoint)
    session = open_client([fleet.endpoint])
    try:
        sim = SimClient(session, fleet.name)
        floor: ServiceClient[TransformStamped] = ServiceClient(
            session, "bench/svc", TransformStamped
        )
        clock = SimClock(session, fleet.name)
        grabber = ObjectGrabber(session, fleet.name)
        latencies(sim, 20)  # warm up
        floor_latencies(floor, 20)
        at_rest: list[float] = []
        floor_at_rest: list[float] = []
        while len(at_rest) < n:
            at_rest += latencies(sim, BLOCK)
            floor_at_rest += floor_latencies(floor, BLOCK)
        speeds: list[float] = []
        errors: list[BaseException] = []

        def pick_and_place() -> None:
            try:
                for _ in range(cycles):
                    sim.reset()
                    started, sim0 = time.monotonic(), clock.now()
                    grabber.grab(1000, PICK)
                    grabber.dropoff(1000, PLACE)
                    speeds.append((clock.now() - sim0) / (time.monotonic() - started))
            except BaseException as exc:  # reported below
                errors.append(exc)

        worker = threading.Thread(target=pick_and_place, daemon=True)
        worker.start()
        moving: list[float] = []
        floor_moving: list[float] = []
        while worker.is_alive():
            moving += latencies(sim, BLOCK)
            floor_moving += floor_latencies(floor, BLOCK)
        worker.join(120.0)
        clock.close()
        if errors:
            raise errors[0]
    finally:
        session.close()
        server.terminate()
        server.wait(10.0)
    return {
        "at_rest": summary(at_rest),
        "moving": summary(moving),
        "floor": {"at_rest": summary(floor_at_rest), "moving": summary(floor_moving)},
        "sim_speed_median": statistics.median(speeds) if speeds else float("nan"),
        "cycles": len(speeds),
    }


def idle_cpu(fleet: Fleet, seconds: float) -> dict[str, Any]:
    """CPU of each process of the idle fleet and of a bare session over ``seconds`` [% of one
    core]."""
    bare = subprocess.Popen(
        [sys.executable, "-c", BARE_SESSION, fleet.endpoint, str(seconds + 30)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert bare.stdout is not None and bare.stdout.readline().strip() == "ready"
        time.sleep(3.0)  # the fleet settles: the block at rest, the loops paced
        pids = {**fleet.pids(), "(bare session)": bare.pid}
        pids["supervisor"] = fleet.supervisor_pid or 0
        if fleet.router_pid is not None:
            pids["router"] = fleet.router_pid
        pids = {name: pid for name, pid in pids.items() if pid}
        before = {name: cpu_seconds(pid) for name, pid in pids.items()}
        t0 = time.monotonic()
        time.sleep(seconds)
        wall = time.monotonic() - t0
        after = {name: cpu_seconds(pid) for name, pid in pids.items()}
    finally:
        bare.terminate()
        bare.wait(10.0)
    percent = {name: 100.0 * (after[name] - before[name]) / wall for name in pids}
    fleet_total = sum(v for k, v in percent.items() if k != "(bare session)")
    return {"seconds": wall, "percent": percent, "fleet_total_percent": fleet_total}


def bench_robot(robot: str, n: int, cycles: int, idle: float, rate: str = "max") -> dict[str, Any]:
    name = f"{robot}-bench-{os.getpid()}"  # a fleet of its own on a shared machine
    with Fleet(robot, name=name, overrides={"executor.rate": rate}, ready_timeout=120) as fleet:
        cpu = idle_cpu(fleet, idle)
        latency = query_latency(fleet, n, cycles)
    return {"robot": robot, "idle_cpu": cpu, "query": latency}


def print_report(results: list[dict[str, Any]]) -> None:
    print(
        "sim/get_model_state round trip at --rate max [ms]: at rest (baseline, same run) and"
        f" during pick-and-places; goal p99 <= {LATENCY_P99_GOAL_MS:g} ms while moving"
    )
    print(
        "  floor: the same round trip to a service that does nothing, in a process of its own,"
        " alternating with it"
    )
    print(
        f"{'robot':<8}{'rest med':>9}{'rest p99':>9}{'move med':>9}{'move p99':>9}{'move max':>9}"
        f"{'p99 x':>7}{'queries':>8}{'sim x real':>11}{'floor rest':>11}{'floor move':>11}"
    )
    for r in results:
        q = r["query"]
        floor = q["floor"]
        print(
            f"{r['robot']:<8}{q['at_rest']['median_ms']:>9.2f}{q['at_rest']['p99_ms']:>9.2f}"
            f"{q['moving']['median_ms']:>9.2f}{q['moving']['p99_ms']:>9.2f}"
            f"{q['moving']['max_ms']:>9.2f}"
            f"{q['moving']['p99_ms'] / q['at_rest']['p99_ms']:>7.2f}"
            f"{q['moving']['count']:>8}{q['sim_speed_median']:>11.1f}"
            f"{floor['at_rest']['p99_ms']:>11.2f}{floor['moving']['p99_ms']:>11.2f}"
        )
    print("  (rest / move p99, floor: p99 of the do-nothing service at rest / while moving)")
    print()
    print("idle fleet at --rate max, no goals: CPU per process [% of one core]")
    for r in results:
        cpu = r["idle_cpu"]
        goal = IDLE_GOAL_PERCENT.get(r["robot"])
        bare = cpu["percent"]["(bare session)"]
        print(
            f"{r['robot']}: fleet total {cpu['fleet_total_percent']:.1f} %"
            + (f" (goal <= {goal:g} %)" if goal is not None else "")
            + f" over {cpu['seconds']:.0f} s; bare Zenoh session {bare:.2f} %"
        )
        for name, value in sorted(cpu["percent"].items()):
            if name != "(bare session)":
                print(f"    {name:<16}{value:>7.2f} %")


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--robots", nargs="+", default=["ur10", "baxter"])
    parser.add_argument("--n", type=int, default=500, help="queries per condition")
    parser.add_argument("--cycles", type=int, default=6, help="pick-and-places while querying")
    parser.add_argument("--idle", type=float, default=30.0, help="idle window [s]")
    parser.add_argument(
        "--rate",
        default="max",
        help="the executor's rate (a factor: the same simulation speed"
        " for two versions of the loop)",
    )
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args()
    results = [bench_robot(r, args.n, args.cycles, args.idle, args.rate) for r in args.robots]
    print_report(results)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

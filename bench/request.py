"""Benchmark of one cart_move request's fixed cost through a real fleet (issue 21).

Run from the repository root: ``python bench/request.py [--robot ur10] [--runs N] [--json FILE]``.
A trivial plan (a joint move to where the arm is: no path to speak of, the scene still asked) and
a GET_Q_DATA through a UR10 fleet at real time, beside an empty action goal on the bare bus (an
action server in this process, the same client), in alternating rounds: wall median and p95
[ms], the client's and cart_move's CPU per request [ms], and the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from compose.testing import Fleet
from objectgrabber.bus.action import ActionClient, ActionServer
from objectgrabber.bus.session import open_client
from objectgrabber.sdk.arm import ArmMotionCommander
from schemas.cart_move import CartMoveGoal
from schemas.codes import CartCommand
from schemas.object_grabber import ObjectGrabberGoal, ObjectGrabberResult


def process_cpu(pid: int) -> float:
    """CPU time [s] a process used so far (user + system, Linux ``/proc``; 10 ms ticks)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure(robot: str, runs: int) -> dict[str, dict[str, float]]:
    """Per way (trivial plan, GET_Q_DATA, empty goal): wall median and p95 [ms], client and
    server CPU per request [ms]; and the load average."""
    name = f"request-{robot}-{os.getpid()}"
    with Fleet(robot, name=name, overrides={"executor.rate": "realtime"}, ready_timeout=120) as f:
        session = open_client([f.endpoint])
        bare_key = f"bench/{name}/empty"
        server: ActionServer[ObjectGrabberGoal, ObjectGrabberResult] = ActionServer(
            session,
            bare_key,
            ObjectGrabberGoal,
            lambda _handle: ObjectGrabberResult(0),
            lambda message: ObjectGrabberResult(1, message),
        )
        try:
            arm = ArmMotionCommander(session, f.name)
            bare: ActionClient[ObjectGrabberGoal, ObjectGrabberResult] = ActionClient(
                session, bare_key, ObjectGrabberResult
            )
            q = arm.get_q_data()
            trivial = CartMoveGoal(
                int(CartCommand.PLAN_JSPACE_PATH_CURRENT_TO_QGOAL), q_goal=list(q)
            )
            q_data = CartMoveGoal(int(CartCommand.GET_Q_DATA))
            ways: dict[str, Callable[[], object]] = {
                "empty action goal (bare bus, in process server)": lambda: bare.run(
                    ObjectGrabberGoal(0), timeout=5
                ),
                "GET_Q_DATA": lambda: arm.send(q_data),
                "trivial plan (joint move to where the arm is)": lambda: arm.send(trivial),
            }
            for way in ways.values():
                for _ in range(5):
                    way()
            pid = f.pids()["cart_move"]
            wall: dict[str, list[float]] = {k: [] for k in ways}
            client_cpu = dict.fromkeys(ways, 0.0)
            server_cpu = dict.fromkeys(ways, 0.0)
            load = os.getloadavg()[0]
            for _ in range(runs):
                for key, way in ways.items():
                    s0, p0 = process_cpu(pid), time.process_time()
                    t0 = time.perf_counter()
                    way()
                    wall[key].append((time.perf_counter() - t0) * 1e3)
                    client_cpu[key] += time.process_time() - p0
                    server_cpu[key] += process_cpu(pid) - s0
                    time.sleep(0.02)
            load = (load + os.getloadavg()[0]) / 2
        finally:
            server.close()
            session.close()
    out: dict[str, dict[str, float]] = {}
    for key in ways:
        samples = sorted(wall[key])
        out[key] = {
            "median_ms": statistics.median(samples),
            "p95_ms": samples[int(0.95 * (len(samples) - 1))],
            "client_cpu_ms": client_cpu[key] / runs * 1e3,
            "cart_move_cpu_ms": server_cpu[key] / runs * 1e3,
        }
    out["load"] = {"load": load}
    return out


def main() -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--robot", default="ur10")
    parser.add_argument("--runs", type=int, default=200, help="requests per way")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args()
    res = measure(args.robot, args.runs)
    load = res.pop("load")["load"]
    print(
        f"one request's fixed cost, {args.robot} fleet at real time, {args.runs} rounds, "
        f"load {load:.2f}"
    )
    print(f"{'request':<50} {'median':>7} {'p95':>7} {'client CPU':>10} {'cart_move CPU':>13}")
    for key, r in res.items():
        server = "" if key.startswith("empty") else f"{r['cart_move_cpu_ms']:13.2f}"
        print(
            f"{key:<50} {r['median_ms']:7.2f} {r['p95_ms']:7.2f} {r['client_cpu_ms']:10.2f} "
            f"{server:>13}"
        )
    empty = next(v for k, v in res.items() if k.startswith("empty"))
    plan = next(v for k, v in res.items() if k.startswith("trivial"))
    print(
        f"trivial plan over the empty goal: {plan['median_ms'] - empty['median_ms']:+.2f} ms "
        "wall (the part of a request that cart_move's handling adds to the action round trip; "
        "the empty goal's CPU is its client's and its server's, both in this process)"
    )
    if args.json:
        Path(args.json).write_text(json.dumps({"load": load, **res}, indent=2))


if __name__ == "__main__":
    main()

"""Bus benchmark: a project Service call against a bare Zenoh queryable, in JSON and msgpack,
through a real router; the round trip of an empty action goal; fleet start-up time, and each
service's time to ready beside a bare process importing the same libraries, with services
forked from the zygote (the default) and as one ``python -m`` each (``--start exec``), in the
same run; with the summed PSS of the fleet's processes once it is ready.

    python bench/bus.py [--n 2000] [--json out.json] [--start-only] [--modes zygote exec]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import resource
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from objectgrabber.bus.action import ActionClient  # noqa: E402
from objectgrabber.bus.session import open_client  # noqa: E402
from schemas.object_grabber import ObjectGrabberResult  # noqa: E402

REQUEST = {"target_frame": "world", "source_frame": "system_ref_frame"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def stats(samples: list[float]) -> dict[str, float]:
    arr = np.array(samples) * 1e3
    return {"median_ms": float(np.median(arr)), "p99_ms": float(np.percentile(arr, 99))}


def time_calls(session: Any, key: str, payload: bytes, encoding: str, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t = time.perf_counter()
        replies = list(session.get(key, payload=payload, encoding=encoding, timeout=5))
        out.append(time.perf_counter() - t)
        assert replies and replies[0].ok is not None
    return out


def bench_services(endpoint: str, n: int) -> list[dict[str, Any]]:
    server = subprocess.Popen(
        [sys.executable, str(ROOT / "bench" / "_bus_server.py"), endpoint],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        assert server.stdout is not None and server.stdout.readline().strip() == "ready"
        session = open_client([endpoint])
        rows: list[dict[str, Any]] = []
        bare_medians: dict[str, float] = {}
        for fmt, enc, payload in (
            ("json", "application/json", msgspec.json.encode(REQUEST)),
            ("msgpack", "application/msgpack", msgspec.msgpack.encode(REQUEST)),
        ):
            time_calls(session, "bench/bare", payload, enc, 200)  # warm up
            time_calls(session, "bench/svc", payload, enc, 200)
            bare: list[float] = []
            svc: list[float] = []
            for _ in range(10):  # interleave to share the machine's noise
                bare += time_calls(session, "bench/bare", payload, enc, n // 10)
                svc += time_calls(session, "bench/svc", payload, enc, n // 10)
            b, s = stats(bare), stats(svc)
            bare_medians[fmt] = b["median_ms"]
            rows.append(
                {
                    "figure": f"service call ({fmt})",
                    **s,
                    "baseline": f"bare queryable {b['median_ms']:.3f} ms",
                    "ratio": s["median_ms"] / b["median_ms"],
                    "goal": "<= 1.2",
                }
            )
        client: ActionClient[Any, ObjectGrabberResult] = ActionClient(
            session, "bench/action", ObjectGrabberResult
        )
        for _ in range(20):
            client.run({"action_code": 0}, timeout=5)
        goals = []
        for _ in range(max(50, n // 20)):
            t = time.perf_counter()
            client.run({"action_code": 0}, timeout=5)
            goals.append(time.perf_counter() - t)
        g = stats(goals)
        bare_json = bare_medians["json"]
        rows.append(
            {
                "figure": "empty action goal (send_goal → result)",
                **g,
                "baseline": f"bare queryable {bare_json:.3f} ms",
                "ratio": g["median_ms"] / bare_json,
                "goal": "-",
            }
        )
        rows.extend(bench_goal_history(session, client, g["median_ms"], len(goals)))
        session.close()
        return rows
    finally:
        server.terminate()
        server.wait(10)


def bench_goal_history(
    session: Any, client: ActionClient[Any, ObjectGrabberResult], fresh_ms: float, n: int
) -> list[dict[str, Any]]:
    """The same empty goal with 2,000 more goals kept by the server (results are kept 120 s),
    and the size of a ``status`` publication then: it carries the goals that changed."""
    for _ in range(2000):
        client.run({"action_code": 0}, timeout=5)
    sizes: list[int] = []
    sub = session.declare_subscriber(
        "bench/action/_action/status", lambda sample: sizes.append(len(sample.payload.to_bytes()))
    )
    time.sleep(0.2)  # the subscription reaches the router
    goals = []
    for _ in range(n):
        t = time.perf_counter()
        client.run({"action_code": 0}, timeout=5)
        goals.append(time.perf_counter() - t)
    sub.undeclare()
    g = stats(goals)
    return [
        {
            "figure": "empty action goal, 2,000 goals kept",
            **g,
            "baseline": f"no goals kept {fresh_ms:.3f} ms",
            "ratio": g["median_ms"] / fresh_ms,
            "goal": "<= 1.2",
        },
        {
            "figure": "status publication size, 2,000 kept",
            "unit": "B",
            "median_ms": float(np.median(sizes)) if sizes else float("nan"),
            "p99_ms": float(np.max(sizes)) if sizes else float("nan"),
            "baseline": "-",
            "ratio": float("nan"),
            "goal": "< 1 KB",
        },
    ]


#: Fleet start-up goals [ms] (issue 21).
START_GOAL_MS = {"ur10": 1500.0, "baxter": 2500.0}
#: The supervisor's line for a service that became ready:
#: "HH:MM:SS.mmm supervisor     | NAME: starting -> ready (in X s, pid P)".
READY_LINE = re.compile(r"supervisor\s+\| (\S+): starting -> ready \(in ([0-9.]+) s")


def import_floor(module: str) -> tuple[float, float]:
    """Wall-clock and CPU time [s] of a bare interpreter that imports ``module`` (a service's
    ``__main__``: the same libraries, nothing loaded or connected) and exits."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run([sys.executable, "-c", f"import {module}"], cwd=ROOT, check=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    return wall, cpu


def bench_fleet_start(endpoint: str, fleet: str, start: str = "zygote") -> list[dict[str, Any]]:
    """The fleet's start-up to ready (services started as ``start``: ``zygote`` or ``exec``),
    and each service's time to ready as the supervisor prints it, beside a bare process
    importing the same service's libraries (measured right after)."""
    import psutil

    from compose.fleet import load_fleet
    from compose.testing import Fleet

    t = time.perf_counter()
    with Fleet(
        fleet, endpoint=endpoint, name=f"bench{fleet}{os.getpid()}", extra_args=["--start", start]
    ) as running:
        ready = time.perf_counter() - t
        output = list(running.output)
        cpu = 0.0  # CPU of every process of the fleet up to ready [s]: the load-proof figure
        pss = 0.0  # their summed proportional set size [MB]: shared pages split between users
        for pid in running.all_pids():
            with contextlib.suppress(psutil.Error):
                proc = psutil.Process(pid)
                times = proc.cpu_times()
                cpu += times.user + times.system
                if pid != running.router_pid:  # the fleet's own processes, as with exec
                    pss += proc.memory_full_info().pss / 2**20
    per_service = {
        m.group(1): float(m.group(2)) for m in map(READY_LINE.search, output) if m is not None
    }
    modules = {n: f"{s.module}.__main__" for n, s in load_fleet(fleet).services.items()}
    measured = {n: import_floor(modules[n]) for n in per_service}
    floors = {n: wall for n, (wall, _) in measured.items()}
    cpu_floor = sum(cpu for _, cpu in measured.values())
    tag = f" [{start}]"
    rows = [
        {
            "figure": f"fleet {fleet} start-up to ready{tag}",
            "median_ms": ready * 1e3,
            "p99_ms": float("nan"),
            "baseline": f"slowest bare import {max(floors.values(), default=0) * 1e3:.0f} ms",
            "ratio": ready / max(floors.values()) if floors else float("nan"),
            "goal": f"<= {START_GOAL_MS[fleet]:.0f} ms",
        },
        {
            "figure": f"  {fleet} CPU of all its processes to ready{tag}",
            "median_ms": cpu * 1e3,
            "p99_ms": float("nan"),
            "baseline": f"CPU of the bare imports {cpu_floor * 1e3:.0f} ms",
            "ratio": cpu / cpu_floor if cpu_floor > 0 else float("nan"),
            "goal": "-",
        },
        {
            "figure": f"  {fleet} PSS of its processes at ready{tag}",
            "median_ms": pss,
            "p99_ms": float("nan"),
            "unit": "MB",
            "baseline": "supervisor, zygote (if any), services",
            "ratio": float("nan"),
            "goal": "-",
        },
    ]
    for name, took in per_service.items():
        rows.append(
            {
                "figure": f"  {fleet} {name} to ready{tag}",
                "median_ms": took * 1e3,
                "p99_ms": float("nan"),
                "baseline": f"bare import {floors[name] * 1e3:.0f} ms",
                "ratio": took / floors[name],
                "goal": "-",
            }
        )
    return rows


def median_rows(runs: list[list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Figure by figure (in the first run's order), the median value and ratio of several runs
    of the same figures."""
    by_figure: dict[str, list[dict[str, Any]]] = {}
    for run in runs:
        for row in run:
            by_figure.setdefault(row["figure"], []).append(row)
    rows = []
    for same in by_figure.values():
        row = dict(same[0])
        row["median_ms"] = statistics.median(r["median_ms"] for r in same)
        row["ratio"] = statistics.median(r["ratio"] for r in same)
        rows.append(row)
    return rows


def print_table(rows: list[dict[str, Any]]) -> None:
    print(f"{'figure':<42} {'median':>10} {'p99':>10} {'ratio':>7}  {'goal':<10} baseline")
    for r in rows:
        print(
            f"{r['figure']:<42} {r['median_ms']:>8.3f}{r.get('unit', 'ms'):<2} "
            f"{r['p99_ms']:>8.3f}{r.get('unit', 'ms'):<2} "
            f"{r['ratio']:>7.2f}  {r['goal']:<10} {r['baseline']}"
        )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n", type=int, default=2000, help="calls per configuration")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    parser.add_argument("--no-fleet", action="store_true", help="skip the fleet start-up figure")
    parser.add_argument("--start-only", action="store_true", help="only the fleet start-up figures")
    parser.add_argument("--starts", type=int, default=3, help="fleet starts per robot (median)")
    parser.add_argument(
        "--modes",
        nargs="+",
        choices=["zygote", "exec"],
        default=["zygote", "exec"],
        help="how the services start (grabber up --start), each measured in the same run",
    )
    args = parser.parse_args()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = subprocess.Popen(
        [sys.executable, "-m", "objectgrabber.cli.main", "router", "--listen", endpoint],
        stdout=subprocess.DEVNULL,
        cwd=ROOT,
    )
    try:
        deadline = time.monotonic() + 10
        while True:
            try:
                open_client([endpoint]).close()
                break
            except Exception:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        load_before = os.getloadavg()
        rows = [] if args.start_only else bench_services(endpoint, args.n)
        if not args.no_fleet:
            for fleet in ("ur10", "baxter"):
                runs: dict[str, list[list[dict[str, Any]]]] = {m: [] for m in args.modes}
                for _ in range(args.starts):  # interleaved: both modes see the same load
                    for mode in args.modes:
                        runs[mode].append(bench_fleet_start(endpoint, fleet, mode))
                for mode in args.modes:
                    rows += median_rows(runs[mode])
        load = os.getloadavg()
    finally:
        router.terminate()
        router.wait(10)
    print_table(rows)
    if not args.no_fleet:
        print(
            f"load average (1, 5, 15 min): before {' '.join(f'{x:.2f}' for x in load_before)}, "
            f"after {' '.join(f'{x:.2f}' for x in load)}"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

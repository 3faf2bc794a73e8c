"""Many cells on one router: what a 2nd, 3rd, 4th fleet costs the others and the machine.

One router (``python -m compose.router``, as a supervisor starts it) on a free loopback port;
fleets ``cell1`` … ``cellN`` (UR10, Baxter, UR10, Baxter, …; executors at ``--rate max``) are
added one at a time, each with its own run folder. After each start, every cell runs the
example task (grab at the pick-up pose, drop off at the drop-off pose, then back, so no reset
between cycles) over and over for a fixed time, while a prober per cell times a service round
trip (``hw/state``) every 0.2 s. Per fleet count:

* tasks per minute in total and per cell (a task: one grab and its drop-off, the block checked
  where it was asked to be: 1 cm, 3°);
* median cycle (wall clock) per robot against the same robot alone in this run (the ratio;
  Baxter alone is measured at the end, once the others stopped), round trip likewise;
* CPU of every process over the window (% of one core; by service, summed over the cells), of
  the router, of this client process, and the machine's busy share (2 cores = 200 %);
* memory: router RSS; per fleet the RSS and PSS (shared pages split between their users) of
  all its processes (supervisor and services), per service in the table of the last count;
* start-up time of the N-th fleet (``grabber up`` to ready, the other cells idle);
* in the one-cell window, what cell1 publishes, by key class (bytes/s and messages/s from a
  subscriber to ``grabber/cell1/**``), and what the router reads from all its sessions per
  second (``/proc/<pid>/io``, every query, reply and publication, framing included).

    python bench/cells.py [--cells 4] [--seconds 90] [--quick] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import statistics
import subprocess
import sys
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import psutil

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from cycle import pose_error  # noqa: E402

from compose.process import spawn, stop_group  # noqa: E402
from compose.testing import Fleet, free_endpoint  # noqa: E402
from objectgrabber.bus.session import open_client  # noqa: E402
from objectgrabber.example_task import PICK, PLACE  # noqa: E402
from objectgrabber.sdk import ObjectGrabber, SimClient, TaskFailed  # noqa: E402
from objectgrabber.sdk.sim import HardwareClient  # noqa: E402

ROBOTS = ("ur10", "baxter")
PROBE_PERIOD = 0.2  # [s] between two round-trip probes of one cell


def robot_of(n: int) -> str:
    """The robot of cell ``n`` (1-based): UR10 and Baxter by turns."""
    return ROBOTS[(n - 1) % len(ROBOTS)]


@dataclass
class CellRun:
    """What one cell did in one window."""

    cycles: list[float] = field(default_factory=list)  # wall-clock [s] of good cycles
    failures: dict[str, int] = field(default_factory=dict)
    round_trips: list[float] = field(default_factory=list)  # [s]


def work(session: Any, fleet: str, until: float, run: CellRun, forward: list[bool]) -> None:
    """Example tasks until ``until`` (monotonic [s]); only cycles ending by then count.
    ``forward[0]``: the block is at the pick-up pose (flipped after every good cycle)."""
    grabber = ObjectGrabber(session, fleet, timeout=300)
    sim = SimClient(session, fleet, timeout=30)
    while time.monotonic() < until:
        pick, place = (PICK, PLACE) if forward[0] else (PLACE, PICK)
        started = time.monotonic()
        try:
            grabber.grab(1000, pick)
            grabber.dropoff(1000, place)
            position, angle = pose_error(sim, place)
        except TaskFailed as exc:
            run.failures[exc.name] = run.failures.get(exc.name, 0) + 1
            sim.reset()  # the block back at the pick-up pose, the arm at its waiting pose
            forward[0] = True
            continue
        if position > 0.01 or angle > math.radians(3):
            run.failures["pose error"] = run.failures.get("pose error", 0) + 1
            sim.reset()
            forward[0] = True
            continue
        forward[0] = not forward[0]
        if time.monotonic() <= until:
            run.cycles.append(time.monotonic() - started)


def probe(session: Any, fleet: str, until: float, run: CellRun) -> None:
    """Time ``hw/state`` calls every :data:`PROBE_PERIOD` until ``until``."""
    hw = HardwareClient(session, fleet, timeout=10)
    while time.monotonic() < until:
        started = time.perf_counter()
        hw.state()
        run.round_trips.append(time.perf_counter() - started)
        time.sleep(PROBE_PERIOD)


def key_class(key: str) -> str:
    """``grabber/<cell>/object_grabber/_action/feedback/<id>`` → ``object_grabber/_action/
    feedback``; ``grabber/<cell>/hw/state`` → ``hw/state``; ``…/joint_states`` → itself."""
    parts = key.split("/")[2:]
    if len(parts) > 1 and parts[1] == "_action":
        return "/".join(parts[:3])
    if parts and parts[0] in ("sim", "hw", "camera", "_node", "params", "json"):
        return "/".join(parts[:2])
    return parts[0] if parts else key


#: Every first key segment a fleet uses but ``json`` (a subscriber there would switch the JSON
#: mirror of every publication on, and measure that instead).
SEGMENTS = (
    "params", "frames", "manip_query", "gripper", "executor", "cart_move", "object_grabber",
    "follow_joint_trajectory", "joint_states", "clock", "object_finder", "coordinator",
    "camera", "sim", "hw", "_node", "_supervisor",
)  # fmt: skip


class Traffic:
    """Bytes and messages per key class published under ``grabber/<fleet>/`` (not ``json``)."""

    def __init__(self, session: Any, fleet: str) -> None:
        self.bytes: dict[str, int] = defaultdict(int)
        self.messages: dict[str, int] = defaultdict(int)
        self._lock = threading.Lock()
        self._subs = [
            session.declare_subscriber(f"grabber/{fleet}/{seg}{tail}", self._on_sample)
            for seg in SEGMENTS
            for tail in ("", "/**")
        ]

    def _on_sample(self, sample: Any) -> None:
        with self._lock:
            cls = key_class(str(sample.key_expr))
            self.bytes[cls] += len(sample.payload.to_bytes())
            self.messages[cls] += 1

    def close(self) -> dict[str, dict[str, int]]:
        for sub in self._subs:
            sub.undeclare()
        with self._lock:
            return {c: {"bytes": self.bytes[c], "messages": self.messages[c]} for c in self.bytes}


def router_bytes(port: int) -> tuple[int, int]:
    """Bytes the router's TCP connections on ``port`` received and sent so far (``ss -ti``)."""
    out = subprocess.run(
        ["ss", "-tinH", "state", "established", f"( sport = :{port} )"],
        capture_output=True,
        text=True,
        timeout=10,
        check=True,
    ).stdout
    received = sum(int(m) for m in re.findall(r"bytes_received:(\d+)", out))
    sent = sum(int(m) for m in re.findall(r"bytes_sent:(\d+)", out))
    return received, sent


def fleet_processes(fleet: Fleet) -> dict[str, psutil.Process]:
    """``{service: process}`` of a fleet, its supervisor included."""
    procs = {name: psutil.Process(pid) for name, pid in fleet.pids().items()}
    if fleet.supervisor_pid is not None:
        procs["supervisor"] = psutil.Process(fleet.supervisor_pid)
    return procs


def cpu_seconds(proc: psutil.Process) -> float:
    times = proc.cpu_times()
    return float(times.user + times.system)


def memory_mb(proc: psutil.Process) -> tuple[float, float, float]:
    """RSS, PSS and USS [MB]."""
    info = proc.memory_full_info()
    return info.rss / 2**20, info.pss / 2**20, info.uss / 2**20


def window(
    fleets: list[Cell], router: psutil.Process, endpoint: str, seconds: float, traffic: bool
) -> dict[str, Any]:
    """Every cell busy for ``seconds``; the figures of the window."""
    procs = {f.name: fleet_processes(f) for f in fleets}
    me = psutil.Process()
    sessions = [open_client([endpoint]) for _ in fleets]
    watcher = Traffic(sessions[0], fleets[0].name) if traffic else None
    runs = {f.name: CellRun() for f in fleets}
    cpu0 = {(c, s): cpu_seconds(p) for c, ps in procs.items() for s, p in ps.items()}
    port = int(endpoint.rsplit(":", 1)[1])
    router0, me0, io0 = cpu_seconds(router), cpu_seconds(me), router_bytes(port)
    machine0 = psutil.cpu_times()
    started = time.monotonic()
    until = started + seconds
    threads = []
    for session, fleet in zip(sessions, fleets, strict=True):
        run = runs[fleet.name]
        threads += [
            threading.Thread(target=work, args=(session, fleet.name, until, run, fleet.forward)),
            threading.Thread(target=probe, args=(session, fleet.name, until, run)),
        ]
    for t in threads:
        t.start()
    time.sleep(max(0.0, until - time.monotonic()))
    elapsed = time.monotonic() - started
    cpu = {k: (cpu_seconds(procs[k[0]][k[1]]) - v) / elapsed * 100 for k, v in cpu0.items()}
    router_cpu = (cpu_seconds(router) - router0) / elapsed * 100
    client_cpu = (cpu_seconds(me) - me0) / elapsed * 100
    io1 = router_bytes(port)
    router_in, router_out = ((b - a) / elapsed for a, b in zip(io0, io1, strict=True))
    machine1 = psutil.cpu_times()
    busy = sum(machine1) - sum(machine0) - (machine1.idle - machine0.idle)
    machine_busy = busy / (sum(machine1) - sum(machine0)) * psutil.cpu_count() * 100
    load = os.getloadavg()
    published = watcher.close() if watcher else {}
    tokens = (
        sum(
            1
            for r in sessions[0].liveliness().get(f"grabber/{fleets[0].name}/**", timeout=5)
            if r.ok
        )
        if traffic
        else 0
    )  # every router of a factory holds these, for every cell
    for t in threads:
        t.join(600)  # the cycles under way end by themselves; they do not count
    for session in sessions:
        session.close()
    by_service: dict[str, float] = defaultdict(float)
    for (_, service), value in cpu.items():
        by_service[service] += value
    memory = {
        c: {s: memory_mb(p) for s, p in ps.items()} for c, ps in procs.items()
    }  # after the window: every mesh, plan and cache loaded
    return {
        "cells": len(fleets),
        "seconds": elapsed,
        "load_average": load,
        "per_cell": {
            name: {
                "robot": f.robot,
                "tasks": len(runs[name].cycles),
                "tasks_per_min": len(runs[name].cycles) / elapsed * 60,
                "cycle_s_median": statistics.median(runs[name].cycles)
                if runs[name].cycles
                else math.nan,
                "failures": runs[name].failures,
                "round_trip_ms_median": statistics.median(runs[name].round_trips) * 1e3,
                "round_trip_ms_p95": quantile(runs[name].round_trips, 0.95) * 1e3,
                "memory_mb": {
                    s: dict(zip(("rss", "pss", "uss"), m, strict=True))
                    for s, m in memory[name].items()
                },
                "cpu": sum(v for (c, _), v in cpu.items() if c == name),
                "cpu_s_per_task": sum(v for (c, _), v in cpu.items() if c == name)
                / 100
                * elapsed
                / max(1, len(runs[name].cycles)),
                "rss_mb": sum(m[0] for m in memory[name].values()),
                "pss_mb": sum(m[1] for m in memory[name].values()),
            }
            for name, f in ((f.name, f) for f in fleets)
        },
        "tasks_per_min": sum(len(r.cycles) for r in runs.values()) / elapsed * 60,
        "round_trip_ms_median": statistics.median([x for r in runs.values() for x in r.round_trips])
        * 1e3,
        "cpu_by_service": dict(sorted(by_service.items(), key=lambda kv: -kv[1])),
        "router_cpu": router_cpu,
        "router_rss_mb": router.memory_info().rss / 2**20,
        "router_in_bytes_per_s": router_in,
        "router_out_bytes_per_s": router_out,
        "client_cpu": client_cpu,
        "machine_busy": machine_busy,
        "liveliness_tokens": tokens,
        "published": {
            c: {"bytes_per_s": v["bytes"] / elapsed, "messages_per_s": v["messages"] / elapsed}
            for c, v in sorted(published.items(), key=lambda kv: -kv[1]["bytes"])
        },
    }


def quantile(samples: list[float], q: float) -> float:
    ordered = sorted(samples)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))] if ordered else math.nan


class Cell(Fleet):
    """A fleet of the benchmark: its robot and where its block lies."""

    def __init__(self, n: int, endpoint: str, rate: str = "max") -> None:
        self.robot = robot_of(n)
        super().__init__(
            self.robot,
            name=f"cell{n}",
            endpoint=endpoint,
            overrides={"executor.rate": rate},
            ready_timeout=240.0,
        )
        self.forward = [True]  # the block starts at the pick-up pose
        self.startup_s = math.nan

    def start(self) -> Cell:
        started = time.monotonic()
        super().start()
        self.startup_s = time.monotonic() - started
        return self


def print_report(windows: list[dict[str, Any]], alone: dict[str, dict[str, float]]) -> None:
    print(
        "\nN cells on one router, every cell running the example task back and forth "
        "(executors at --rate max); ratios against the same robot alone, measured in this run"
    )
    head = (
        f"{'N':>2}{'load':>6}{'tasks/min':>10}  {'per cell':<24}{'UR10 cyc':>9}{'ratio':>6}"
        f"{'Bax cyc':>8}{'ratio':>6}{'rtt ms':>7}{'p95':>6}{'ratio':>6}{'router':>8}"
        f"{'r MB':>6}{'client':>7}{'busy':>6}{'start s':>8}  fleet RSS/PSS MB"
    )
    print(head + "   (router, client, busy: % of one core; busy of 200 %)")
    base_rtt = windows[0]["round_trip_ms_median"]
    for w in windows:
        cells = w["per_cell"]
        cyc = {
            r: statistics.median([c["cycle_s_median"] for c in cells.values() if c["robot"] == r])
            if any(c["robot"] == r for c in cells.values())
            else math.nan
            for r in ROBOTS
        }
        ratio = {r: cyc[r] / alone[r]["cycle_s_median"] for r in ROBOTS}
        per_cell = " ".join(f"{c['tasks_per_min']:.1f}" for c in cells.values())
        memory = " ".join(f"{c['rss_mb']:.0f}/{c['pss_mb']:.0f}" for c in cells.values())
        print(
            f"{w['cells']:>2}{w['load_average'][0]:>6.1f}{w['tasks_per_min']:>10.1f}  "
            f"{per_cell:<24}{cyc['ur10']:>9.2f}{ratio['ur10']:>6.2f}{cyc['baxter']:>8.2f}"
            f"{ratio['baxter']:>6.2f}{w['round_trip_ms_median']:>7.2f}"
            f"{statistics.median([c['round_trip_ms_p95'] for c in cells.values()]):>6.1f}"
            f"{w['round_trip_ms_median'] / base_rtt:>6.2f}{w['router_cpu']:>8.1f}"
            f"{w['router_rss_mb']:>6.0f}{w['client_cpu']:>7.1f}{w['machine_busy']:>6.0f}"
            f"{w['startup_s']:>8.1f}  {memory}"
        )
    for r in ROBOTS:
        a = alone[r]
        print(
            f"   {r} alone: cycle {a['cycle_s_median']:.2f} s, "
            f"round trip {a['round_trip_ms_median']:.2f} ms"
        )
    failures = {
        f"N={w['cells']} {name}": c["failures"]
        for w in windows
        for name, c in w["per_cell"].items()
        if c["failures"]
    }
    if failures:
        print(f"   failed tasks: {failures}")
    print("\nper cell: tasks/min, median cycle [s], CPU of all its processes [% of one core],")
    print("CPU seconds per task (load-independent), round trip median / p95 [ms]")
    for w in windows:
        for name, c in w["per_cell"].items():
            print(
                f"  N={w['cells']} {name:<6} {c['robot']:<7}{c['tasks_per_min']:>7.1f}"
                f"{c['cycle_s_median']:>7.2f}{c['cpu']:>7.1f}{c['cpu_s_per_task']:>7.2f}"
                f"{c['round_trip_ms_median']:>7.2f}{c['round_trip_ms_p95']:>7.1f}"
            )
    print("\nCPU by service over the window, % of one core, summed over the cells")
    services = list(windows[-1]["cpu_by_service"])
    print(f"{'N':>2}  " + "".join(f"{s[:13]:>14}" for s in services))
    for w in windows:
        print(
            f"{w['cells']:>2}  "
            + "".join(f"{w['cpu_by_service'].get(s, 0):>14.1f}" for s in services)
        )
    print("\nmemory per process after the last window, MB (RSS / PSS / USS)")
    last = windows[-1]["per_cell"]
    names = sorted({s for c in last.values() for s in c["memory_mb"]})
    print(
        f"{'service':<16}" + "".join(f"{n + ' (' + c['robot'] + ')':>22}" for n, c in last.items())
    )
    for s in names:
        row = "".join(
            "{:>22}".format("{rss:.0f} / {pss:.0f} / {uss:.0f}".format(**c["memory_mb"][s]))
            if s in c["memory_mb"]
            else f"{'-':>22}"
            for c in last.values()
        )
        print(f"{s:<16}{row}")
    print_traffic(windows[0], "at --rate max")


def print_traffic(w: dict[str, Any], how: str) -> None:
    """What cell1 published in window ``w``, by key class, and the router's TCP traffic."""
    cell = w["per_cell"]["cell1"]
    print(
        f"\ncell1 ({cell['robot']}) alone, running the task {how} ({cell['tasks_per_min']:.1f} "
        f"tasks/min): what it publishes, by key class; the router received "
        f"{w['router_in_bytes_per_s'] / 1e3:.1f} kB/s and sent "
        f"{w['router_out_bytes_per_s'] / 1e3:.1f} kB/s on all its connections (TCP payload: "
        f"queries, replies, publications, framing; this client's included); "
        f"{w['liveliness_tokens']} liveliness tokens under grabber/cell1/"
    )
    print(f"{'key class':<42}{'kB/s':>9}{'msg/s':>9}")
    for cls, v in w["published"].items():
        print(f"{cls:<42}{v['bytes_per_s'] / 1e3:>9.2f}{v['messages_per_s']:>9.1f}")


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--cells", type=int, default=4, help="the most fleets at once")
    parser.add_argument("--seconds", type=float, default=90.0, help="length of a window [s]")
    parser.add_argument("--quick", action="store_true", help="windows of 40 s")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args()
    seconds = 40.0 if args.quick else args.seconds
    endpoint = free_endpoint()
    router_proc = spawn(
        [sys.executable, "-m", "compose.router", "--listen", endpoint], stdout=subprocess.DEVNULL
    )
    cells: list[Cell] = []
    windows: list[dict[str, Any]] = []
    alone: dict[str, dict[str, float]] = {}
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                open_client([endpoint]).close()
                break
            except Exception:
                if time.monotonic() > deadline or router_proc.poll() is not None:
                    raise
                time.sleep(0.1)
        router = psutil.Process(router_proc.pid)
        for n in range(1, args.cells + 1):
            cell = Cell(n, endpoint)
            cells.append(cell)
            cell.start()
            print(f"cell{n} ({cell.robot}) ready in {cell.startup_s:.1f} s", flush=True)
            w = window(list(cells), router, endpoint, seconds, traffic=n == 1)
            w["startup_s"] = cell.startup_s
            windows.append(w)
            print(
                f"  {n} cells: {w['tasks_per_min']:.1f} tasks/min, load {w['load_average'][0]:.1f}",
                flush=True,
            )
            if n == 1:
                alone[cell.robot] = w["per_cell"][cell.name]
        for cell in cells[2:]:
            cell.stop()
        if len(cells) > 1:
            cells[0].stop()
            w = window([cells[1]], router, endpoint, seconds, traffic=False)
            alone[cells[1].robot] = w["per_cell"][cells[1].name]
            windows.append({**w, "startup_s": math.nan, "alone": True})
        for cell in cells:
            cell.stop()
        real_time = Cell(1, endpoint, rate="realtime").start()
        cells.append(real_time)
        traffic = window([real_time], router, endpoint, seconds, traffic=True)
        real_time.stop()
    finally:
        for cell in cells:
            cell.stop()
        stop_group(router_proc)
    shown = [w for w in windows if not w.get("alone")]
    for r in ROBOTS:
        alone.setdefault(r, {"cycle_s_median": math.nan, "round_trip_ms_median": math.nan})
    print_report(shown, alone)
    print_traffic(traffic, "the same at --rate realtime, as a real cell runs")
    if args.json:
        Path(args.json).write_text(
            json.dumps({"windows": windows, "alone": alone, "realtime": traffic}, indent=2)
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

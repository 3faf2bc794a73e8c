"""Memory benchmark: is the fleet's memory bounded under a long run?

Starts a UR10 fleet (``--rate max``) and runs rounds of what a long hostile run does: spawn and
delete models, pick-and-place goals, manip_query requests, oversized payloads and a large
snapshot. After each
round it reads the resident memory (RSS) of the executor, cart_move, object_grabber and the
router. A leak grows every round; a bounded process levels off. The table compares the growth
over the second half of the rounds with the growth over the first half (ratio ≈ 0: bounded).

    python bench/memory.py [--rounds 8] [--models 100] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from compose.testing import Fleet  # noqa: E402
from objectgrabber.bus.service import ServiceClient  # noqa: E402
from objectgrabber.bus.session import open_client  # noqa: E402
from objectgrabber.sdk import ObjectGrabber, SimClient, object_pose  # noqa: E402
from schemas.geometry import Point, Pose, Quaternion  # noqa: E402
from schemas.sim import Snapshot, SpawnModel  # noqa: E402

WATCHED = ("executor", "cart_move", "object_grabber", "manip_query")
PICK = object_pose(0.5, -0.35, 0.7921, yaw=2.0011)


def rss_mb(pid: int) -> float:
    """Resident memory of ``pid`` [MB]."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return math.nan


def one_round(session: Any, fleet: str, models: int) -> None:
    """Spawn and delete ``models`` boxes, one pick-and-place, 200 queries, 20 oversized ones
    and one 1024 × 1024 snapshot."""
    sim = SimClient(session, fleet, timeout=60)
    for i in range(models):
        pose = Pose(Point(-1.0 - 0.3 * (i % 10), -1.0 - 0.3 * (i // 10), 0.1), Quaternion())
        sim.spawn_model(SpawnModel(f"m{i}", "box", [0.1, 0.1, 0.1], 0.1, pose))
    for i in range(models):
        sim.delete_model(f"m{i}")
    grabber = ObjectGrabber(session, fleet, timeout=120)
    grabber.grab(1000, PICK)
    grabber.dropoff(1000, PICK)
    manip = ServiceClient[Any](session, f"grabber/{fleet}/manip_query")
    for _ in range(200):
        manip.call({"object_id": 1000, "gripper_id": 1, "query_code": 10})
    big = b"x" * (2 << 20)  # refused unread (over 1 MiB)
    for _ in range(20):
        list(session.get(f"grabber/{fleet}/manip_query", payload=big, timeout=5))
    sim.snapshot(Snapshot(width=1024, height=1024))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rounds", type=int, default=8)
    parser.add_argument("--models", type=int, default=100, help="models spawned per round")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args()
    samples: dict[str, list[float]] = {}
    with Fleet(
        "ur10", name="membench", overrides={"executor.rate": "max"}, ready_timeout=120
    ) as fleet:  # its run folder is removed afterwards
        session = open_client([fleet.endpoint])
        try:
            pids = {name: fleet.pids()[name] for name in WATCHED}
            if fleet.router_pid is not None:
                pids["router"] = fleet.router_pid
            started = time.monotonic()
            for k in range(args.rounds + 1):
                if k:
                    one_round(session, fleet.name, args.models)
                for name, pid in pids.items():
                    samples.setdefault(name, []).append(rss_mb(pid))
                print(f"round {k}: " + ", ".join(f"{n} {v[-1]:.0f}" for n, v in samples.items()))
            seconds = time.monotonic() - started
        finally:
            session.close()
    rows = []
    half = args.rounds // 2
    for name, mb in samples.items():
        first, second = mb[half] - mb[0], mb[-1] - mb[half]
        rows.append(
            {
                "figure": f"{name} RSS [MB]",
                "start": mb[0],
                "end": mb[-1],
                "growth_first_half": first,
                "growth_second_half": second,
                "ratio": second / first if first > 0.5 else math.nan,
            }
        )
    print(
        f"\n{args.rounds} rounds of {args.models} spawned+deleted models, a pick-and-place, 200 "
        f"queries, 20 oversized payloads and a 1024² snapshot ({seconds:.0f} s)"
    )
    print(f"{'figure':<26} {'start':>7} {'end':>7} {'1st half':>9} {'2nd half':>9} {'ratio':>6}")
    for r in rows:
        print(
            f"{r['figure']:<26} {r['start']:>7.1f} {r['end']:>7.1f} "
            f"{r['growth_first_half']:>+9.1f} {r['growth_second_half']:>+9.1f} {r['ratio']:>6.2f}"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

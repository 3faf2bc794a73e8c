"""Every benchmark in one run (``make bench``): a table per benchmark on stdout and all figures
in one JSON file (default ``out/bench.json``).

    python bench/run_all.py [--quick] [--json out/bench.json]

``--quick`` runs fewer repetitions, 20 random pick-and-places in sequence per robot (one seed)
instead of 200 for each of two seeds, 20 / 10
perception scenes instead of 100 / 30, 10 viewer point clouds instead of 30, 20 obstacle
scenes per robot instead of 100 and 20 coordinator trials instead of 500, and 40 s windows of
the many-cells
benchmark instead of 90 s and 2 fleets' worth of services forked instead of 3.

The last table is the scorecard (``bench/scorecard.py``): every goal of the performance and
perception issues beside its figure from this run, met or not.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

from scorecard import print_scorecard  # noqa: E402


def run(name: str, argv: list[str], results: dict[str, object]) -> None:
    """Run one benchmark script, echo its table, keep its JSON."""
    print(f"\n=== {name} " + "=" * max(0, 70 - len(name)), flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "figures.json"
        started = time.monotonic()
        args = [sys.executable, str(ROOT / "bench" / argv[0]), *argv[1:]]
        proc = subprocess.run([*args, "--json", str(out)], cwd=ROOT)
        results[name] = {
            "exit_code": proc.returncode,
            "seconds": round(time.monotonic() - started, 1),
            "figures": json.loads(out.read_text()) if out.exists() else None,
        }


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parser.add_argument("--json", default=str(ROOT / "out" / "bench.json"))
    args = parser.parse_args()
    results: dict[str, object] = {}
    n = ["--n", "500"] if args.quick else ["--n", "2000"]
    run("bus: service vs bare Zenoh, action overhead, fleet start-up", ["bus.py", *n], results)
    run("manip_query latency", ["manip_query.py", *n], results)
    run("JSON mirror and moving frames", ["introspection.py", *n], results)
    run("motion planning", ["motion.py", "--runs", "20" if args.quick else "100"], results)
    run(
        "one cart_move request's fixed cost",
        ["request.py", "--runs", "100" if args.quick else "600"],
        results,
    )
    run(
        "simulation speed: the executor's loop vs a bare PyBullet loop",
        ["sim_speed.py", "--rounds", "7" if args.quick else "21"],
        results,
    )
    run(
        "executor: query latency at --rate max, idle CPU",
        [
            "executor.py",
            "--n",
            "200" if args.quick else "500",
            "--idle",
            "10" if args.quick else "30",
        ],
        results,
    )
    run(
        "memory over a long run (bounded?)",
        ["memory.py", "--rounds", "4" if args.quick else "8"],
        results,
    )
    run(
        "pick-and-place cycle, simulation speed, random poses",
        ["cycle.py", *(["--n", "20", "--seeds", "7"] if args.quick else ["--n", "200"])],
        results,
    )
    run(
        "planning around obstacles (OMPL), random scenes",
        ["obstacles.py", "--scenes", "20" if args.quick else "100"],
        results,
    )
    run(
        "perception: depth camera and object_finder against ground truth",
        [
            "perception.py",
            "--n",
            "20" if args.quick else "100",
            "--clutter",
            "10" if args.quick else "30",
        ],
        results,
    )
    run(
        "the viewer's point cloud: depth, deprojection, encoding",
        ["viewer_cloud.py", "--n", "10" if args.quick else "30"],
        results,
    )
    run(
        "many cells on one router",
        ["cells.py", *(["--quick"] if args.quick else [])],
        results,
    )
    run(
        "coordinator soak",
        ["soak.py", "--trials", "20" if args.quick else "500"],
        results,
    )
    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(results, indent=2))
    print_scorecard(results)
    print(f"\nfigures written to {path}")
    return max(int(r["exit_code"]) for r in results.values())  # type: ignore[index]


if __name__ == "__main__":
    sys.exit(main())

"""Soak: many coordinator trials per robot at ``--rate max``, as the endless tester runs them.

Each trial puts the block at a random reachable pose on the table, asks the coordinator to move
it (MANIP_OBJECT with the camera: find, grab, drop off, look again) and reads the block's true
pose from the simulator. Reports per robot: success rate against the goal (≥ 99.5 %), failure
codes, placement error (median, p95, max), cycle time in wall-clock seconds, and whether any
service restarted or grew in memory (RSS of every fleet process after the first trial and at
the end).

    python bench/soak.py [--trials 500] [--robots ur10 baxter] [--seed 0] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import psutil

from compose.testing import Fleet
from examples.coordinator_tester import Tally, run_trial
from objectgrabber.bus.session import open_client
from objectgrabber.sdk import Coordinator, SimClient
from objectgrabber.sdk.gripper import GripperClient
from schemas.codes import ObjectId

#: The goal: share of trials that end MANIP_SUCCESS.
SUCCESS_GOAL = 0.995


def memory_mb(fleet: Fleet) -> dict[str, float]:
    """RSS of each of the fleet's services [MB]."""
    found: dict[str, float] = {}
    for name, pid in fleet.pids().items():
        try:
            found[name] = psutil.Process(pid).memory_info().rss / 1e6
        except psutil.Error:
            found[name] = float("nan")
    return found


def soak(robot: str, trials: int, seed: int, log: Path | None) -> dict[str, Any]:
    """Run ``trials`` trials on a fresh fleet of ``robot``; the figures."""
    rng = np.random.default_rng(seed)
    tally = Tally()
    args = argparse.Namespace(dropoff="random", speed_factor=1.0)
    out = log.open("w", encoding="utf-8") if log is not None else None
    with Fleet(robot, overrides={"executor.rate": "max"}, ready_timeout=120) as fleet:
        session = open_client([fleet.endpoint])
        try:
            cell = Coordinator(session, fleet.name)
            sim = SimClient(session, fleet.name)
            gripper = GripperClient(session, fleet.name, timeout=10.0)
            rest_z = cell.on_table(ObjectId.TOY_BLOCK_ID, 0.0, 0.0).pose.position.z
            pids_before = dict(fleet.pids())
            memory_before: dict[str, float] = {}
            for index in range(1, trials + 1):
                record = run_trial(args, index, rng, sim, gripper, cell, rest_z)
                tally.add(record)
                if out is not None:
                    out.write(json.dumps(record) + "\n")
                if index == 1:
                    memory_before = memory_mb(fleet)
                if not record["success"]:
                    print(
                        f"  {robot} trial {index}: {record['manip_return']}: {record['message']}",
                        flush=True,
                    )
            memory_after = memory_mb(fleet)
            restarted = sorted(
                name for name, pid in fleet.pids().items() if pids_before.get(name) != pid
            )
        finally:
            session.close()
            if out is not None:
                out.close()
    errors = tally.errors_mm
    return {
        "robot": robot,
        **tally.summary(),
        "placement_error_mm_p95": float(np.percentile(errors, 95)) if errors else None,
        "restarted": restarted,
        "memory_mb_first": {k: round(v, 1) for k, v in memory_before.items()},
        "memory_mb_last": {k: round(v, 1) for k, v in memory_after.items()},
    }


def print_report(rows: list[dict[str, Any]]) -> None:
    print(
        f"coordinator soak (MANIP_OBJECT with the camera, random pick-up and drop-off, "
        f"--rate max); goal: >= {SUCCESS_GOAL * 100:.1f} % MANIP_SUCCESS, no restart, "
        "memory flat"
    )
    print(
        f"{'robot':<8}{'trials':>7}{'success':>9}{'mm med':>8}{'mm p95':>8}{'mm max':>8}"
        f"{'deg med':>8}{'cycle s':>8}{'restarts':>9}{'MB +':>7}  failures"
    )
    for r in rows:
        growth = sum(r["memory_mb_last"].values()) - sum(r["memory_mb_first"].values())
        failures = {k: v for k, v in r["codes"].items() if k != "MANIP_SUCCESS"}

        def fmt(value: Any, spec: str = ">8.2f") -> str:
            return format(value, spec) if isinstance(value, (int, float)) else f"{'-':>8}"

        print(
            f"{r['robot']:<8}{r['trials']:>7}{(r['success_rate'] or 0) * 100:>8.1f}%"
            f"{fmt(r['placement_error_mm_median'])}{fmt(r['placement_error_mm_p95'])}"
            f"{fmt(r['placement_error_mm_max'])}{fmt(r['yaw_error_deg_median'])}"
            f"{fmt(r['cycle_wall_s_median'])}{len(r['restarted']):>9}{growth:>7.0f}  "
            f"{failures or 'none'}"
        )
    print("(memory: RSS of every service summed, after the first trial and at the end)")


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--trials", "--n", type=int, default=500, help="trials per robot")
    parser.add_argument("--robots", nargs="+", default=["ur10", "baxter"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--log-dir", type=Path, help="one JSON line per trial, a file per robot")
    parser.add_argument("--json", help="write the figures here")
    args = parser.parse_args()
    rows = []
    for robot in args.robots:
        log = args.log_dir / f"soak-{robot}.jsonl" if args.log_dir else None
        if log is not None:
            log.parent.mkdir(parents=True, exist_ok=True)
        rows.append(soak(robot, args.trials, args.seed, log))
    print_report(rows)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""The endless tester: put the toy block somewhere random, have the coordinator move it, log it.

Each trial puts the block at a random reachable pose on the table (through the simulator's
``sim/set_model_state``: the only thing the simulator is used for), runs MANIP_OBJECT — the
coordinator finds the block, grabs it, drops it off, looks again — and reads the block's true
final pose back from the simulator. One JSON line per trial goes to ``--log`` (poses, codes,
errors, durations); a running success rate is printed; Ctrl-C stops after cancelling the running
goal and prints the summary. ``--trials 0`` runs until stopped.

    python examples/coordinator_tester.py --fleet ur10 --trials 20 --seed 1 --log runs/ur10.jsonl
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import msgspec
import numpy as np

from examples.coordinator_common import coordinator, open_session, parser
from objectgrabber.bus.errors import BusError
from objectgrabber.placement import placement_error
from objectgrabber.sdk import ManipFailed, SimClient, object_pose
from objectgrabber.sdk.gripper import GripperClient
from robots.catalogue import load_object_catalogue
from schemas.codes import GripperCommand, ManipReturn, ObjectId
from schemas.geometry import PoseStamped

#: The region of the table both arms reach [m] (x, y in system_ref_frame).
REGION_X = (0.50, 0.72)
REGION_Y = (-0.35, -0.05)
#: The fixed drop-off of ``--dropoff fixed``: the example client's [m, m, rad].
FIXED_DROPOFF = (0.5, -0.35, math.pi)
#: Least distance between a pick-up and a random drop-off [m] (the block is 0.2 m long).
MIN_TRAVEL = 0.12
#: The block's model in the simulator, and its catalogue entry.
BLOCK_MODEL = "toy_block"
BLOCK = load_object_catalogue()[ObjectId.TOY_BLOCK_ID]


@dataclass
class Tally:
    """Counts and figures of the trials so far."""

    trials: int = 0
    successes: int = 0
    codes: Counter[str] = field(default_factory=Counter)
    errors_mm: list[float] = field(default_factory=list)
    errors_deg: list[float] = field(default_factory=list)
    durations: list[float] = field(default_factory=list)

    def add(self, record: dict[str, Any]) -> None:
        self.trials += 1
        self.codes[record["manip_return"]] += 1
        if record["success"]:
            self.successes += 1
        if record.get("true_error_mm") is not None:
            self.errors_mm.append(record["true_error_mm"])
            self.errors_deg.append(record["true_yaw_error_deg"])
        self.durations.append(record["wall_s"])

    @property
    def rate(self) -> float:
        return self.successes / self.trials if self.trials else math.nan

    def summary(self) -> dict[str, Any]:
        def median(values: list[float]) -> float | None:
            return round(statistics.median(values), 3) if values else None

        return {
            "trials": self.trials,
            "successes": self.successes,
            "success_rate": round(self.rate, 4) if self.trials else None,
            "codes": dict(self.codes),
            "placement_error_mm_median": median(self.errors_mm),
            "placement_error_mm_max": round(max(self.errors_mm), 3) if self.errors_mm else None,
            "yaw_error_deg_median": median(self.errors_deg),
            "cycle_wall_s_median": median(self.durations),
        }


def random_pose(rng: np.random.Generator, z: float) -> PoseStamped:
    """A block pose in the reachable region of the table, any yaw."""
    return object_pose(
        float(rng.uniform(*REGION_X)),
        float(rng.uniform(*REGION_Y)),
        z,
        yaw=float(rng.uniform(-math.pi, math.pi)),
    )


def trial_poses(rng: np.random.Generator, z: float, mode: str) -> tuple[PoseStamped, PoseStamped]:
    """A trial's pick-up and drop-off (the fixed one, or random), at least MIN_TRAVEL apart."""
    while True:
        pick = random_pose(rng, z)
        if mode == "fixed":
            x, y, yaw = FIXED_DROPOFF
            place = object_pose(x, y, z, yaw)
        else:
            place = random_pose(rng, z)
        a, b = pick.pose.position, place.pose.position
        if math.hypot(a.x - b.x, a.y - b.y) >= MIN_TRAVEL:
            return pick, place


def run_trial(
    args: argparse.Namespace,
    index: int,
    rng: np.random.Generator,
    sim: SimClient,
    gripper: GripperClient,
    cell: Any,
    rest_z: float,
) -> dict[str, Any]:
    """One trial: place the block, move it, read where it really ended."""
    pick, place = trial_poses(rng, rest_z, args.dropoff)
    sim.set_model_state(BLOCK_MODEL, pick.pose)
    started = time.monotonic()
    record: dict[str, Any] = {
        "trial": index,
        "pick": msgspec.to_builtins(pick.pose),
        "dropoff": msgspec.to_builtins(place.pose),
    }
    try:
        result = cell.move(ObjectId.TOY_BLOCK_ID, place, speed_factor=args.speed_factor)
    except ManipFailed as failure:
        result = failure.result
    record["wall_s"] = round(time.monotonic() - started, 3)
    record.update(
        manip_return_code=result.manip_return_code,
        manip_return=ManipReturn(result.manip_return_code).name,
        object_grabber_return_code=result.object_grabber_return_code,
        object_finder_return_code=result.object_finder_return_code,
        message=result.message,
        seen=msgspec.to_builtins(result.object_pose.pose) if result.object_pose else None,
    )
    true_pose = sim.get_model_state(BLOCK_MODEL)
    dxy, dz, dyaw = placement_error(true_pose, place.pose, BLOCK)
    record.update(
        true_pose=msgspec.to_builtins(true_pose),
        true_error_mm=round(math.hypot(dxy, dz) * 1000, 3),
        true_yaw_error_deg=round(math.degrees(dyaw), 3),
    )
    record["success"] = result.manip_return_code == ManipReturn.MANIP_SUCCESS
    if not record["success"]:
        recover(gripper, cell)
    return record


def recover(gripper: GripperClient, cell: Any) -> None:
    """After a failed trial: let go of anything held and move the arm out of the way."""
    try:
        gripper.command(GripperCommand.RELEASE)
        cell.move_to_pre_pose()
    except (BusError, ManipFailed) as exc:
        print(f"    recovery after the failed trial: {exc}", file=sys.stderr)


def log_line(out: TextIO | None, record: dict[str, Any]) -> None:
    if out is not None:
        out.write(json.dumps(record) + "\n")
        out.flush()


def main() -> int:
    p = parser(__doc__)
    p.add_argument("--trials", type=int, default=10, help="number of trials (0: until Ctrl-C)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the block poses")
    p.add_argument("--log", type=Path, help="append one JSON line per trial to this file")
    p.add_argument("--dropoff", choices=["fixed", "random"], default="random", help="drop-off pose")
    p.add_argument("--speed-factor", type=float, default=1.0, help="motion speed scale")
    args = p.parse_args()
    args.quiet = True
    session = open_session(args)
    if session is None:
        return 3
    rng = np.random.default_rng(args.seed)
    tally = Tally()
    out = None
    if args.log is not None:
        args.log.parent.mkdir(parents=True, exist_ok=True)
        out = args.log.open("a", encoding="utf-8")
    cell = coordinator(session, args)
    code = 0
    try:
        sim = SimClient(session, args.fleet)
        gripper = GripperClient(session, args.fleet, timeout=10.0)
        rest_z = cell.on_table(ObjectId.TOY_BLOCK_ID, 0.0, 0.0).pose.position.z
        index = 0
        while args.trials == 0 or index < args.trials:
            index += 1
            record = run_trial(args, index, rng, sim, gripper, cell, rest_z)
            tally.add(record)
            log_line(out, record)
            print(
                f"trial {index}: {record['manip_return']:<16} error {record['true_error_mm']:6.2f}"
                f" mm {record['true_yaw_error_deg']:5.2f}° {record['wall_s']:6.2f} s   "
                f"success {tally.successes}/{tally.trials} ({tally.rate * 100:.1f} %)",
                flush=True,
            )
    except KeyboardInterrupt:
        cell.cancel()
        code = 130
    except (BusError, ManipFailed) as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = 1
    finally:
        if out is not None:
            out.close()
        session.close()
    summary = tally.summary()
    print("summary: " + json.dumps(summary), flush=True)
    if code == 0 and tally.successes < tally.trials:
        code = 1
    return code


if __name__ == "__main__":
    sys.exit(main())

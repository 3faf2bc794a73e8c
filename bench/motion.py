"""Benchmark of cart_move's motion core on both robots: IK, planning times, plan durations.

Run from the repository root: ``python bench/motion.py [--runs N] [--robots ur10 baxter]``.
Prints one table per measure. Goals: a grab's three motions planned in ≤ 50 ms; the example
task's planned duration ≤ 1.15 × its time-optimal bound.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from objectgrabber import example_task
from objectgrabber import transforms as tf
from objectgrabber.transforms import Matrix, inverse, make, translation
from robots.spec import load_robot
from services.cart_move.collision import AllowedContacts, CollisionChecker, pair
from services.cart_move.errors import UnreachableError
from services.cart_move.kinematics import ArmKinematics
from services.cart_move.planner import CollisionQuery, MotionPlanner, Plan
from services.cart_move.world import AttachedObject, Obstacle, obstacles_from_world

BLOCK = (0.2, 0.035, 0.035)
GRIP_OFFSET = {"ur10": 0.0175, "baxter": 0.0}
#: The simulator's world file without its toy block: the table and the floor.
TABLE = obstacles_from_world(exclude=("toy_block",))


def object_pose(yaw: float) -> Matrix:
    return tf.rotation_z(yaw, (*example_task.BLOCK_XY, example_task.BLOCK_Z))


def timings_ms(fn: Callable[[], object], runs: int) -> list[float]:
    """Wall-clock times of ``runs`` calls [ms]."""
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return times


def median_ms(fn: Callable[[], object], runs: int) -> float:
    """Median wall-clock time of ``runs`` calls [ms]."""
    return statistics.median(timings_ms(fn, runs))


class Bench:
    def __init__(self, robot: str) -> None:
        start = time.perf_counter()
        self.kin = ArmKinematics(load_robot(robot))
        self.load_kin = time.perf_counter() - start
        start = time.perf_counter()
        self.checker = CollisionChecker(self.kin.spec)
        self.load_checker = time.perf_counter() - start
        self.planner = MotionPlanner(self.kin, self.checker)
        self.robot = robot
        self.T_go = make((0.0, 0.0, GRIP_OFFSET[robot]), (0.0, 1.0, 0.0, 0.0))
        back = translation(0.0, 0.0, -0.1)
        self.grasp = object_pose(example_task.PICK_YAW) @ inverse(self.T_go)
        self.approach = self.grasp @ back
        self.place = object_pose(math.pi) @ inverse(self.T_go)
        self.drop_approach = self.place @ back
        self.held = AttachedObject("toy_block", "box", BLOCK, self.T_go)
        self.touch_block = AllowedContacts(always=frozenset({pair("gripper", "toy_block")}))

    def world(self, yaw: float | None) -> None:
        block = [] if yaw is None else [Obstacle("toy_block", "box", BLOCK, object_pose(yaw))]
        self.checker.set_world([*TABLE, *block])

    def grab(self) -> list[Plan]:
        pl = self.planner
        self.world(example_task.PICK_YAW)
        approach = pl.plan_joint_to_pose(self.kin.waiting_pose, self.approach)
        grasp = pl.plan_line(
            approach.q_end, self.grasp, 1.0, CollisionQuery(None, self.touch_block)
        )
        self.world(None)
        lift = AllowedContacts(near_start=frozenset({pair("attached", "table")}))
        depart = pl.plan_line(grasp.q_end, self.approach, 1.0, CollisionQuery(self.held, lift))
        return [approach, grasp, depart]

    def dropoff(self, q_start: np.ndarray) -> list[Plan]:
        pl = self.planner
        self.world(None)
        carry = pl.plan_joint_to_pose(q_start, self.drop_approach, 1.0, CollisionQuery(self.held))
        down = AllowedContacts(near_end=frozenset({pair("attached", "table")}))
        place = pl.plan_line(carry.q_end, self.place, 1.0, CollisionQuery(self.held, down))
        self.world(math.pi)
        leave = pl.plan_line(
            place.q_end, self.drop_approach, 1.0, CollisionQuery(None, self.touch_block)
        )
        return [carry, place, leave]


def row(cells: list[str], widths: list[int]) -> str:
    return "  ".join(
        c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths, strict=True))
    )


def table(title: str, header: list[str], rows: list[list[str]]) -> None:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    print(f"\n{title}")
    print(row(header, widths))
    print("  ".join("-" * w for w in widths))
    for r in rows:
        print(row(r, widths))


Row = list[str]


def measure(robot: str, b: Bench, runs: int) -> tuple[Row, Row, Row, Row]:
    """One robot's rows: load times [s], IK times, planning times [ms], durations [s]."""
    kin = b.kin
    load = [robot, f"{b.load_kin:.2f}", f"{b.load_checker:.2f}"]
    q_approach = kin.ik(b.approach, kin.waiting_pose)
    rng = np.random.default_rng(0)
    seeded = median_ms(lambda: kin.ik_local(b.grasp, q_approach), runs)
    far = median_ms(lambda: kin.ik_local(b.approach, kin.waiting_pose), runs)
    cold_times, cold_ok = [], 0
    for _ in range(runs * 3):
        seed = kin.random_joints(rng)
        start = time.perf_counter()
        try:
            kin.ik_local(b.approach, seed, max_iterations=60)
            cold_ok += 1
        except UnreachableError:
            pass  # a failed cold start is what this column measures
        cold_times.append(time.perf_counter() - start)
    full = median_ms(lambda: kin.ik_solutions(b.approach, kin.waiting_pose, restarts=8), runs)
    ik = [
        robot,
        f"{seeded:.3f}",
        f"{far:.3f}",
        f"{statistics.median(cold_times) * 1e3:.3f}",
        f"{cold_ok / len(cold_times):.0%}",
        f"{full:.2f}",
    ]

    b.world(None)
    joint = median_ms(lambda: b.planner.plan_joint_to_pose(kin.waiting_pose, b.approach), runs)
    joint_q = median_ms(lambda: b.planner.plan_joint(kin.waiting_pose, q_approach), runs)
    b.world(example_task.PICK_YAW)
    touch = CollisionQuery(None, b.touch_block)
    line = median_ms(lambda: b.planner.plan_line(q_approach, b.grasp, 1.0, touch), runs)
    plain = MotionPlanner(kin)
    line_free = median_ms(lambda: plain.plan_line(q_approach, b.grasp), runs)
    grab_times = timings_ms(b.grab, runs)
    grab_ms, grab_best = statistics.median(grab_times), min(grab_times)
    grab = b.grab()
    drop_ms = median_ms(lambda: b.dropoff(grab[-1].q_end), runs)
    plan = [
        robot,
        f"{joint_q:.1f}",
        f"{joint:.1f}",
        f"{line:.1f}",
        f"{line_free:.1f}",
        f"{grab_ms:.1f}",
        f"{grab_best:.1f}",
        f"{drop_ms:.1f}",
    ]

    plans = [*grab, *b.dropoff(grab[-1].q_end)]
    total = sum(p.duration for p in plans)
    bound = sum(p.bound for p in plans)
    motions = " ".join(f"{p.duration:.2f}/{p.bound:.2f}" for p in plans)
    dur = [robot, f"{total:.3f}", f"{bound:.3f}", f"{total / bound:.3f}", motions]
    return load, ik, plan, dur


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=30, help="repetitions per timing")
    parser.add_argument("--robots", nargs="+", default=["ur10", "baxter"])
    args = parser.parse_args()
    runs = args.runs

    benches = {robot: Bench(robot) for robot in args.robots}
    rows = [measure(robot, b, runs) for robot, b in benches.items()]
    load_rows, ik_rows, plan_rows, dur_rows = (list(col) for col in zip(*rows, strict=True))

    table("load [s]", ["robot", "placo", "pybullet"], load_rows)
    table(
        "IK [ms, median] (seeded: grasp from approach joints; far: approach from waiting pose;"
        " cold: one start from a random seed; restarts: seeded + 8 random, distinct solutions)",
        ["robot", "seeded", "far", "cold", "cold ok", "restarts"],
        ik_rows,
    )
    table(
        "planning [ms, median] (with collision checks unless 'no coll.'; grab = approach "
        "joint move + 0.1 m grasp line + 0.1 m depart line, goal ≤ 50 ms; best = fastest run, "
        "the figure least disturbed by other load on the machine)",
        [
            "robot",
            "joint→q",
            "joint→pose",
            "line 0.1m",
            "line no coll.",
            "grab (3)",
            "grab best",
            "dropoff (3)",
        ],
        plan_rows,
    )
    table(
        "example task duration [s] vs time-optimal bound (goal ratio ≤ 1.15); motions "
        "approach, grasp, depart, drop approach, place, depart as duration/bound",
        ["robot", "planned", "bound", "ratio", "motions"],
        dur_rows,
    )


if __name__ == "__main__":
    main()

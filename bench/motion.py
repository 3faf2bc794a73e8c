"""Benchmark of cart_move's motion core on both robots: IK, planning times, plan durations.

Run from the repository root: ``python bench/motion.py [--runs N] [--robots ur10 baxter]
[--fleet-runs N] [--json FILE]``. Prints one table per measure. Goals: a grab's three motions
planned in ≤ 50 ms; through the fleet within 5 ms of in process; the example task's planned
duration ≤ 1.15 × its time-optimal bound.

Through the fleet: a real fleet per robot (its executor at real time, as a cell runs), and a
client asking cart_move for a grab's three motions as the object grabber does (one request,
the motions chained with ``then``), and as it did before (three requests, each from the
previous plan's end by ``q_start``), in alternating rounds with the same three plans made in
this process (same planner, the fleet's scene, cart_move's collision queries), so that the
machine's load falls on all three alike.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import msgspec

from compose.testing import Fleet
from objectgrabber import example_task
from objectgrabber import transforms as tf
from objectgrabber.bus.session import open_client
from objectgrabber.sdk.arm import ArmMotionCommander
from objectgrabber.sdk.manip_query import ManipQueryClient
from objectgrabber.sdk.sim import HardwareClient, SimClient
from objectgrabber.transforms import Matrix, inverse, make, translation
from robots.spec import load_robot
from schemas.cart_move import CartMoveGoal
from schemas.codes import CartCommand, QueryCode
from services.cart_move.collision import AllowedContacts, CollisionChecker, pair
from services.cart_move.errors import UnreachableError
from services.cart_move.kinematics import ArmKinematics
from services.cart_move.planner import CollisionQuery, MotionPlanner, Plan
from services.cart_move.scene import Scene
from services.cart_move.world import AttachedObject, Obstacle, obstacles_from_world
from services.object_grabber.keyposes import key_poses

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
#: The planning table's columns after the robot's name.
PLAN_COLUMNS = ("joint_q", "joint_pose", "line", "line_free", "grab", "grab_best", "dropoff")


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


#: The example fleets' gripper ids (compose/<robot>.toml).
GRIPPER_ID = {"ur10": 1, "baxter": 4}
#: Goal: a grab planned through the fleet within this of the same grab in process [ms].
FLEET_GOAL_MS = 5.0


def through_fleet(robot: str, b: Bench, runs: int) -> dict[str, float]:
    """Medians [ms] of a grab's three plans: in this process, through a real fleet in one
    request (``then``) and in three requests, in alternating rounds; the mean CPU per grab
    [ms] of this process and cart_move's; and the load average."""
    name = f"motion-{robot}-{os.getpid()}"
    with Fleet(robot, name=name, overrides={"executor.rate": "realtime"}, ready_timeout=120) as f:
        session = open_client([f.endpoint])
        try:
            arm = ArmMotionCommander(session, f.name)
            manip = ManipQueryClient(session, f.name)
            codes = (
                QueryCode.GET_APPROACH_POSE_TRANSFORMS,
                QueryCode.GET_GRASP_POSE_TRANSFORMS,
                QueryCode.GET_DEPART_POSE_TRANSFORMS,
            )
            rel = [manip.poses(1000, GRIPPER_ID[robot], code)[0] for code in codes]
            poses = key_poses(example_task.PICK, *rel)
            goals = [
                CartMoveGoal(command, des_pose_gripper=pose, object_pose=example_task.PICK)
                for command, pose in (
                    (CartCommand.PLAN_JSPACE_PATH_CURRENT_TO_CART_GRIPPER_POSE, poses.approach),
                    (CartCommand.PLAN_PATH_CURRENT_TO_GOAL_GRIPPER_POSE, poses.grasp),
                    (CartCommand.PLAN_PATH_CURRENT_TO_GOAL_GRIPPER_POSE, poses.depart),
                )
            ]
            chained = msgspec.structs.replace(goals[0], then=goals[1:])
            same = same_plans_in_process(b, session, f.name, goals)

            def one_request() -> None:
                assert len(arm.send(chained).plans) == 3

            def three_requests() -> None:
                q: list[float] = []
                for goal in goals:
                    q = arm.send(msgspec.structs.replace(goal, q_start=q)).q_arm

            ways = {"in process": same, "one request": one_request, "three": three_requests}
            for way in ways.values():  # warm-up: first plans load and cache
                way()
            cart_move = f.pids()["cart_move"]
            times: dict[str, list[float]] = {k: [] for k in ways}
            cpu = dict.fromkeys(ways, 0.0)
            load = os.getloadavg()[0]
            for _ in range(runs):
                for key, way in ways.items():
                    cpu0, served0 = time.process_time(), process_cpu(cart_move)
                    times[key] += timings_ms(way, 1)
                    cpu[key] += time.process_time() - cpu0 + process_cpu(cart_move) - served0
                    time.sleep(0.05)  # as between a grabber's tasks: no back-to-back caches
            load = (load + os.getloadavg()[0]) / 2
        finally:
            session.close()
    out = {key: statistics.median(t) for key, t in times.items()}
    cpu_ms = {f"{key} cpu": total / runs * 1e3 for key, total in cpu.items()}
    return {**out, **cpu_ms, "load": load}


def same_plans_in_process(
    b: Bench, session: Any, fleet: str, goals: list[CartMoveGoal]
) -> Callable[[], list[Plan]]:
    """The grab cart_move plans for ``goals`` (approach, grasp, depart), as a function that
    plans it in this process: the same planner settings, the fleet's scene (asked once here)
    and the collision queries cart_move builds from it; what it leaves out is the transport
    and the scene's round trip per request."""
    scene = Scene("cafe_table", SimClient(session, fleet), HardwareClient(session, fleet), b.robot)
    q0 = np.array(ArmMotionCommander(session, fleet).get_q_data())
    tool = b.planner.tool_pose(q0)
    state = scene.state(tool)
    obstacles = scene.obstacles(state)
    assert goals[0].object_pose is not None
    obj = tf.from_pose(goals[0].object_pose.pose)  # system_ref_frame = world
    targets = [tf.from_pose(g.des_pose_gripper.pose) for g in goals if g.des_pose_gripper]

    def plan() -> list[Plan]:
        pl = b.planner
        b.checker.set_world(obstacles)
        approach = pl.plan_joint_to_pose(q0, targets[0], 1.0, scene.query(state, tool, False, obj))
        grasp = pl.plan_line(approach.q_end, targets[1], 1.0, scene.query(state, tool, True, obj))
        depart = pl.plan_line(grasp.q_end, targets[2], 1.0, scene.query(state, tool, True, obj))
        return [approach, grasp, depart]

    return plan


def process_cpu(pid: int) -> float:
    """CPU time [s] a process used so far (user + system, Linux ``/proc``; 10 ms ticks)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=30, help="repetitions per timing")
    parser.add_argument("--robots", nargs="+", default=["ur10", "baxter"])
    parser.add_argument(
        "--fleet-runs", type=int, default=30, help="rounds through a fleet per robot (0: none)"
    )
    parser.add_argument("--json", help="write the figures to this file")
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
    fleet: dict[str, dict[str, float]] = {}
    if args.fleet_runs > 0:
        fleet = {robot: through_fleet(robot, b, args.fleet_runs) for robot, b in benches.items()}
        table(
            "a grab's three plans through the fleet vs in process [ms, median of alternating "
            f"rounds] (goal: within {FLEET_GOAL_MS:g} ms; one request as the grabber asks, with "
            "then; three requests chained by q_start, as before; CPU: mean per grab of this "
            "process and cart_move's, the less load-sensitive figure; load average of the run)",
            [
                "robot",
                "in process",
                "one request",
                "difference",
                "three",
                "difference",
                "CPU: in process / one / three",
                "load",
            ],
            [
                [
                    robot,
                    f"{f['in process']:.1f}",
                    f"{f['one request']:.1f}",
                    f"{f['one request'] - f['in process']:+.1f}",
                    f"{f['three']:.1f}",
                    f"{f['three'] - f['in process']:+.1f}",
                    f"{f['in process cpu']:.1f} / {f['one request cpu']:.1f} / "
                    f"{f['three cpu']:.1f}",
                    f"{f['load']:.1f}",
                ]
                for robot, f in fleet.items()
            ],
        )
    table(
        "example task duration [s] vs time-optimal bound (goal ratio ≤ 1.15); motions "
        "approach, grasp, depart, drop approach, place, depart as duration/bound",
        ["robot", "planned", "bound", "ratio", "motions"],
        dur_rows,
    )
    if args.json:
        figures = {
            "planning_ms": {
                r[0]: dict(zip(PLAN_COLUMNS, map(float, r[1:]), strict=True)) for r in plan_rows
            },
            "through_fleet_ms": fleet,
        }
        Path(args.json).write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()

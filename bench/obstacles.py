"""Benchmark of planning around obstacles: random scenes, cart_move's planner, PyBullet execution.

Run from the repository root: ``python bench/obstacles.py [--scenes N] [--quick] [--robots ...]``.

For each robot, random scenes of 1–5 obstacles (bars across the way to the block, posts and boxes
on and around the table) and the toy block at a random pose on the table. The generator keeps a
scene only when the approach pose (0.1 m above the grasp) has a collision-free IK solution (so a
path can exist) and no obstacle sinks into the robot or the table (the executor refuses such a
spawn); it checks, over 48 IK restarts, whether the direct joint move is blocked for every IK
solution, and keeps at most half of the scenes where it is not. Each scene's approach from the
waiting pose is planned by cart_move's planner (direct when free, else OMPL) and executed in the
executor's simulation with the obstacles spawned (posts and boxes with mass); any contact of the
robot with anything during execution, or an obstacle moved by more than 1 mm, is a contact (a
scene in which an obstacle touches the robot at rest is not kept).

Baseline in the same run: the planning time of the scenes whose direct move is free. Goals:
≥ 99 % of solvable scenes planned, planning p50 ≤ 100 ms and p95 ≤ 500 ms, zero contacts.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from objectgrabber.transforms import inverse, make, translation
from schemas.geometry import Pose
from services.cart_move.collision import CollisionChecker
from services.cart_move.errors import CollisionError, MotionError
from services.cart_move.kinematics import ArmKinematics, arm_kinematics
from services.cart_move.planner import DIRECT, MotionPlanner, Plan
from services.cart_move.server import to_joint_trajectory
from services.cart_move.timing import joint_profile
from services.cart_move.world import Obstacle, Shape, obstacles_from_world
from services.executor.errors import ModelOverlapError
from services.executor.world import SimWorld

BLOCK = (0.2, 0.035, 0.035)
GRIP_OFFSET = {"ur10": 0.0175, "baxter": 0.0}
TABLE_TOP = 0.775
TABLE_X = (0.39, 1.31)
TABLE_Y = (-0.45, 0.45)
#: IK restarts (over 3 seeds) the generator uses as "every IK solution".
GENERATOR_RESTARTS = 16
#: Farthest an obstacle may have moved in the simulator without counting as touched [m].
MOVED = 1e-3


@dataclass
class Scene:
    """A random scene: obstacles (name, shape, size, mass, 4×4 pose) and the block's pose."""

    obstacles: list[tuple[str, Shape, tuple[float, ...], float, np.ndarray]]
    block: np.ndarray
    blocked: bool = False


@dataclass
class Outcome:
    """What the planner and the simulator made of one scene."""

    blocked: bool
    planner: str = ""
    planning_ms: float = math.nan
    search_ms: float = math.nan
    ratio: float = math.nan
    failure: str = ""
    contacts: list[str] = field(default_factory=list)


def yaw_pose(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    return make((x, y, z), (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)))


def approach_of(robot: str, block: np.ndarray) -> np.ndarray:
    grip = make((0.0, 0.0, GRIP_OFFSET[robot]), (0.0, 1.0, 0.0, 0.0))
    return block @ inverse(grip) @ translation(0.0, 0.0, -0.1)


def random_scene(rng: np.random.Generator, kin: ArmKinematics, robot: str, blocker: bool) -> Scene:
    """1–5 obstacles around a random block pose; ``blocker``: the first is a bar across the
    tool's way from the waiting pose to the approach pose."""
    x, y = rng.uniform(0.45, 0.7), rng.uniform(-0.45, -0.1)
    block = yaw_pose(x, y, TABLE_TOP + BLOCK[2] / 2, rng.uniform(-math.pi, math.pi))
    out: list[tuple[str, Shape, tuple[float, ...], float, np.ndarray]] = []
    count = int(rng.integers(1, 6))
    if blocker:
        start = kin.fk(kin.waiting_pose)[:3, 3]
        goal = approach_of(robot, block)[:3, 3]
        point = start + rng.uniform(0.55, 0.85) * (goal - start)
        heading = math.atan2(goal[1] - start[1], goal[0] - start[0]) + math.pi / 2
        length = rng.uniform(0.4, 0.8)
        pose = yaw_pose(point[0], point[1], max(point[2], TABLE_TOP + 0.2), heading)
        out.append(("bar_0", "box", (length, 0.04, 0.04), 0.0, pose))
    while len(out) < count:
        i = len(out)
        px, py = rng.uniform(0.3, 1.2), rng.uniform(-0.7, 0.4)
        if math.hypot(px - x, py - y) < 0.17:
            continue  # keep the block graspable
        on_table = TABLE_X[0] + 0.05 < px < TABLE_X[1] - 0.05 and abs(py) < TABLE_Y[1] - 0.05
        base = TABLE_TOP if on_table else 0.0
        if rng.random() < 0.6:
            h = rng.uniform(0.2, 0.5) + (0.0 if on_table else TABLE_TOP)
            size: tuple[float, ...] = (rng.uniform(0.04, 0.08), h)
            out.append((f"post_{i}", "cylinder", size, 1.0, yaw_pose(px, py, base + h / 2)))
        elif on_table:
            size = tuple(float(v) for v in rng.uniform(0.05, 0.2, 3))
            pose = yaw_pose(px, py, base + size[2] / 2, rng.uniform(-math.pi, math.pi))
            out.append((f"box_{i}", "box", size, 1.0, pose))
    return Scene(out, block)


def wire_pose(t: np.ndarray) -> Pose:
    from objectgrabber import transforms as tf

    return tf.to_pose(t)


class RobotBench:
    def __init__(self, robot: str, seed: int) -> None:
        self.robot = robot
        self.kin = arm_kinematics(robot)
        self.checker = CollisionChecker(self.kin.spec)
        self.planner = MotionPlanner(self.kin, self.checker)
        self.world = SimWorld(robot)
        self.rng = np.random.default_rng(seed)
        self.table = obstacles_from_world(exclude=("toy_block",))

    def obstacles(self, scene: Scene) -> list[Obstacle]:
        block = Obstacle("toy_block", "box", BLOCK, scene.block)
        return [*self.table, block, *(Obstacle(n, s, z, p) for n, s, z, _, p in scene.obstacles)]

    def spawn(self, scene: Scene) -> bool:
        """Put the scene into the simulator; False when the executor refuses an obstacle or
        one touches the robot at rest (the executor accepts up to 1 mm: measured, two bars
        resting 0.4–0.9 mm in Baxter's torso counted as contacts before the arm moved)."""
        for name in self.world.list_models()[3:]:
            self.world.delete_model(name)
        self.world.reset()
        self.world.set_model_state("toy_block", wire_pose(scene.block))
        for name, shape, size, mass, pose in scene.obstacles:
            try:
                self.world.spawn_model(name, shape, size, mass, wire_pose(pose))
            except ModelOverlapError:
                return False
        self.world.step(1)
        return not [c for c in self.world.robot_contacts() if c != "ground"]

    def classify(self, scene: Scene) -> bool | None:
        """None: no collision-free goal configuration (unsolvable); else whether the direct
        move is blocked for every IK solution found."""
        self.checker.set_world(self.obstacles(scene))
        goal = approach_of(self.robot, scene.block)
        solutions: list[np.ndarray] = []
        for seed in range(3):
            try:
                found = self.kin.ik_solutions(
                    goal, self.kin.waiting_pose, GENERATOR_RESTARTS, rng=np.random.default_rng(seed)
                )
            except MotionError:
                continue
            solutions += [s.q for s in found if not any(np.allclose(s.q, q) for q in solutions)]
        valid = self.checker.validity()
        free = [q for q in solutions if valid(q)]
        if not free:
            return None
        for q in free:
            try:
                profile = joint_profile(self.kin.waiting_pose, q, self.planner.limits)
                self.checker.check_path(profile.positions)
                return False
            except CollisionError:
                continue
        return True

    def generate(self, n: int) -> tuple[list[Scene], int]:
        """``n`` scenes, at least half blocked; also the number of candidates tried."""
        scenes: list[Scene] = []
        tried = 0
        while len(scenes) < n and tried < 40 * n:
            tried += 1
            free_left = n // 2 - sum(not s.blocked for s in scenes)
            scene = random_scene(self.rng, self.kin, self.robot, self.rng.random() < 0.8)
            kind = self.classify(scene)
            if kind is None or (not kind and free_left <= 0) or not self.spawn(scene):
                continue
            scene.blocked = kind
            scenes.append(scene)
        return scenes, tried

    def run(self, scene: Scene) -> Outcome:
        outcome = Outcome(scene.blocked)
        self.checker.set_world(self.obstacles(scene))
        goal = approach_of(self.robot, scene.block)
        started = time.perf_counter()
        try:
            plan = self.planner.plan_joint_to_pose(self.kin.waiting_pose, goal)
        except MotionError as exc:
            outcome.failure = f"{type(exc).__name__}: {str(exc)[:120]}"
            return outcome
        outcome.planning_ms = (time.perf_counter() - started) * 1e3
        outcome.planner = plan.planner
        outcome.search_ms = plan.planning_time * 1e3
        outcome.ratio = plan.duration / plan.bound if plan.bound > 0 else 1.0
        outcome.contacts = self.execute(scene, plan)
        return outcome

    def execute(self, scene: Scene, plan: Plan) -> list[str]:
        """Run ``plan`` in the simulator; what the robot touched or moved."""
        self.spawn(scene)
        world = self.world
        world.step(24)
        before = {n: world.get_model_state(n).position.as_list() for n, *_ in scene.obstacles}
        execution = world.follow_trajectory(to_joint_trajectory([plan]))
        touched: set[str] = set()
        deadline = world.sim_time + plan.duration + 2.0
        while not execution.done and world.sim_time < deadline:
            world.step(2)
            touched.update(c for c in world.robot_contacts() if c != "ground")
        for name, position in before.items():
            now = world.get_model_state(name).position.as_list()
            if float(np.linalg.norm(np.subtract(now, position))) > MOVED:
                touched.add(f"{name} moved")
        if not execution.done:
            touched.add("execution did not finish")
        return sorted(touched)


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else math.nan


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", type=int, default=100, help="scenes per robot (default 100)")
    parser.add_argument("--quick", action="store_true", help="20 scenes per robot")
    parser.add_argument("--robots", nargs="+", default=["ur10", "baxter"])
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--json", help="write the figures to this file")
    args = parser.parse_args()
    n = 20 if args.quick else args.scenes
    figures: dict[str, dict[str, object]] = {}
    ok = True
    for robot in args.robots:
        bench = RobotBench(robot, args.seed)
        t0 = time.perf_counter()
        scenes, tried = bench.generate(n)
        generated = time.perf_counter() - t0
        outcomes = [bench.run(scene) for scene in scenes]
        solved = [o for o in outcomes if not o.failure]
        around = [o for o in solved if o.planner != DIRECT]
        direct = [o for o in solved if o.planner == DIRECT]
        search = [o.planning_ms for o in around]
        base = statistics.median([o.planning_ms for o in direct]) if direct else math.nan
        contacts = [o for o in solved if o.contacts]
        blocked = sum(s.blocked for s in scenes)
        share = len(solved) / len(scenes) if scenes else 0.0
        row = {
            "scenes": len(scenes),
            "candidates_tried": tried,
            "blocked_for_every_ik_solution": blocked,
            "generation_s": round(generated, 1),
            "planned": len(solved),
            "success_share": round(share, 4),
            "planned_around": len(around),
            "planning_ms_p50": round(percentile(search, 50), 1),
            "planning_ms_p95": round(percentile(search, 95), 1),
            "planning_ms_max": round(max(search, default=math.nan), 1),
            "direct_planning_ms_p50": round(base, 1),
            "duration_over_bound_p50": round(percentile([o.ratio for o in around], 50), 3),
            "duration_over_bound_max": round(max((o.ratio for o in around), default=math.nan), 3),
            "scenes_with_contacts": len(contacts),
            "failures": [o.failure for o in outcomes if o.failure][:5],
            "contacts": [[o.planner, *o.contacts] for o in contacts][:5],
        }
        figures[robot] = row
        p50, p95 = row["planning_ms_p50"], row["planning_ms_p95"]
        met = share >= 0.99 and p50 <= 100 and p95 <= 500 and not contacts  # type: ignore[operator]
        ok = ok and met
        print(f"\n{robot}: {len(scenes)} scenes ({tried} candidates, {generated:.0f} s), "
              f"{blocked} blocked for every IK solution (generator-checked)")  # fmt: skip
        print(f"  {'measure':44s} {'value':>10s}  goal")
        print(f"  {'planned (of solvable scenes)':44s} {share:10.1%}  ≥ 99 %")
        print(f"  {'planned around obstacles (OMPL)':44s} {len(around):10d}")
        print(f"  {'planning around, p50 [ms]':44s} {p50:10.1f}  ≤ 100")
        print(f"  {'planning around, p95 [ms]':44s} {p95:10.1f}  ≤ 500")
        print(f"  {'planning around, max [ms]':44s} {row['planning_ms_max']:10.1f}")
        print(f"  {'baseline: direct plan, p50 [ms]':44s} {base:10.1f}")
        print(f"  {'  ratio around / direct (p50)':44s} {p50 / base if base else math.nan:10.1f}")  # type: ignore[operator]
        print(f"  {'duration / direct bound, p50':44s} {row['duration_over_bound_p50']:10.3f}")
        print(f"  {'duration / direct bound, max':44s} {row['duration_over_bound_max']:10.3f}")
        print(f"  {'executed scenes with contacts':44s} {len(contacts):10d}  0")
        for failure in row["failures"]:  # type: ignore[attr-defined]
            print(f"    failed: {failure}")
        for touched in row["contacts"]:  # type: ignore[attr-defined]
            print(f"    touched: {', '.join(touched)}")
        bench.world.close()
        bench.checker.close()
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    print("\ngoals met" if ok else "\ngoals NOT met")
    return 0


if __name__ == "__main__":
    sys.exit(main())

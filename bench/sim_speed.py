"""Simulation speed of the executor's stepping against a bare PyBullet loop, in one process.

Both run the same world (robot, table, block, floor; same time step and solver settings) through
the same arm motion, a 1 s rest-to-rest move of every joint and back, in alternating rounds:

* executor: the executor's own simulation loop (:class:`SimLoop` at ``--rate max``, with the
  world lock, trajectory interpolation, tracking checks and rest detection; publishers empty);
* bare: ``setJointMotorControlArray`` with precomputed targets and ``stepSimulation``, nothing
  else: the floor for this physics.

    python bench/sim_speed.py [--robots ur10 baxter] [--rounds 5] [--json out.json]

The fleet's own figure (the same loop plus publication, queries and the other processes on the
machine) is in bench/executor.py and bench/cycle.py.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from schemas.trajectory import JointTrajectory, TrajectoryPoint  # noqa: E402
from services.executor.sim_loop import SimLoop  # noqa: E402
from services.executor.timed_trajectory import validate_trajectory  # noqa: E402
from services.executor.world import SimWorld  # noqa: E402

#: Joint travel of the benchmark's move [rad] and its duration [s].
TRAVEL = 0.15
DURATION = 1.0


def rest_to_rest(world: SimWorld, goal: np.ndarray) -> JointTrajectory:
    """From the current joints to ``goal`` [rad] in :data:`DURATION`, at rest at both ends."""
    start = world.arm_positions()
    zeros = [0.0] * len(start)
    return JointTrajectory(
        joint_names=world.arm_joints,
        points=[
            TrajectoryPoint(
                positions=start, velocities=zeros, accelerations=zeros, time_from_start=0.0
            ),
            TrajectoryPoint(
                positions=goal.tolist(),
                velocities=zeros,
                accelerations=zeros,
                time_from_start=DURATION,
            ),
        ],
    )


def executor_round(world: SimWorld, goal: np.ndarray) -> tuple[float, float]:
    """Run the move through the executor's loop; simulated time per wall-clock second and per
    CPU second of the process."""
    trajectory = rest_to_rest(world, goal)
    loop = SimLoop(world, math.inf, lambda: None, lambda: None)
    loop.start()
    try:
        t0, c0, s0 = time.perf_counter(), time.process_time(), world.sim_time
        execution = world.follow_trajectory(trajectory)
        assert execution.wait(60.0), "the move did not end"
        wall, simulated = time.perf_counter() - t0, world.sim_time - s0
        cpu = time.process_time() - c0
    finally:
        loop.stop()
    assert execution.result is not None and execution.result.error_code == 0
    return simulated / wall, simulated / cpu


def bare_round(world: SimWorld, goal: np.ndarray) -> tuple[float, float]:
    """The same move as precomputed motor targets and bare steps; simulated time per wall-clock
    second and per CPU second."""
    trajectory = rest_to_rest(world, goal)
    timed = validate_trajectory(trajectory, world.robot.limits, world.robot.measure_arm()[0])
    steps = math.ceil(DURATION / world.dt) + 1
    targets = [timed.sample(k * world.dt) for k in range(steps)]
    commands = [(q.tolist(), v.tolist()) for q, v in targets]
    c, body, joints = world.client, world.robot.body, world.robot.arm_joints
    forces = world.robot.motor_forces.tolist()
    mode = c.POSITION_CONTROL
    with world.lock:
        t0, c0 = time.perf_counter(), time.process_time()
        for q, v in commands:
            c.setJointMotorControlArray(
                body, joints, mode, targetPositions=q, targetVelocities=v, forces=forces
            )
            c.stepSimulation()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    world.robot.reset_arm(goal)  # where the executor's move would have left it
    world.robot.command_arm(goal.tolist(), [0.0] * len(goal))
    return steps * world.dt / wall, steps * world.dt / cpu


def bench_robot(robot: str, rounds: int) -> dict[str, Any]:
    with SimWorld(robot) as world:
        home = np.array(world.arm_positions())
        room = home + TRAVEL <= world.robot.limits.upper - 0.05
        away = np.where(room, home + TRAVEL, home - TRAVEL)
        executor: list[tuple[float, float]] = []
        bare: list[tuple[float, float]] = []
        for i in range(rounds):
            goal = away if i % 2 == 0 else home
            executor.append(executor_round(world, goal))
            bare.append(bare_round(world, home if i % 2 == 0 else away))
    e = [statistics.median(r[i] for r in executor) for i in (0, 1)]
    b = [statistics.median(r[i] for r in bare) for i in (0, 1)]
    return {
        "robot": robot,
        "rounds": rounds,
        "executor_x_real": e[0],
        "bare_x_real": b[0],
        "ratio": e[0] / b[0],
        "executor_sim_per_cpu_s": e[1],
        "bare_sim_per_cpu_s": b[1],
        "cpu_ratio": e[1] / b[1],
        "executor_all": executor,
        "bare_all": bare,
    }


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--robots", nargs="+", default=["ur10", "baxter"])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args()
    results = [bench_robot(r, args.rounds) for r in args.robots]
    print(
        "simulation speed during an arm move, in process, median of rounds: x real time (wall"
        " clock) and simulated s per CPU s (steadier on a loaded machine); bare: the same"
        " physics and motion with nothing else (same run); goal: close to bare"
    )
    print(
        f"{'robot':<8}{'executor':>10}{'bare':>8}{'ratio':>7}"
        f"{'exec/cpu':>10}{'bare/cpu':>10}{'ratio':>7}"
    )
    for r in results:
        print(
            f"{r['robot']:<8}{r['executor_x_real']:>10.1f}{r['bare_x_real']:>8.1f}"
            f"{r['ratio']:>7.2f}{r['executor_sim_per_cpu_s']:>10.1f}"
            f"{r['bare_sim_per_cpu_s']:>10.1f}{r['cpu_ratio']:>7.2f}"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

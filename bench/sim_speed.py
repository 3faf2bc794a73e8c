"""Simulation speed of the executor's stepping against a bare PyBullet loop, in one process.

Both run the same world (robot, table, block, floor; same time step and solver settings) through
the same arm motion, a 1 s rest-to-rest move of every joint and back, in rounds of one move
each (away, then back home), the loop that goes first changing from round to round:

* executor: the executor's own simulation loop (:class:`SimLoop` at ``--rate max``, with the
  world lock, trajectory interpolation, tracking checks and rest detection; publishers empty);
* bare: ``setJointMotorControlArray`` with precomputed targets and ``stepSimulation``, nothing
  else: the floor for this physics.

    python bench/sim_speed.py [--robots ur10 baxter] [--rounds 21] [--duration 1.0]
                              [--json out.json] [--profile]

The ratio is the median of each round's ratio (the two moves a few tens of milliseconds apart),
not the ratio of the two medians: this machine's speed changes by up to 1.75× within a second
(a fixed Python workload timed between rounds took 18–32 ms of CPU), and two medians taken
over separate rounds can each fall in a different speed.

``--profile`` instead times the parts of the executor's loop during one long move (5 s): each
PyBullet call and loop method it makes, wrapped with a clock (exclusive times: the joint read
inside the trajectory's advance counts as the read), per physics step; "the rest" is the loop's
own Python (and the wrappers' own 0.6 µs a call).

The fleet's own figure (the same loop plus publication, queries and the other processes on the
machine) is in bench/executor.py and bench/cycle.py.
"""

from __future__ import annotations

import argparse
import json
import math
import os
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


def set_duration(duration: float) -> None:
    """The benchmark's move takes ``duration`` [s]."""
    global DURATION
    DURATION = duration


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


class _Spans:
    """Exclusive wall-clock time [ns] and calls per name of wrapped callables."""

    def __init__(self) -> None:
        self.time: dict[str, int] = {}
        self.calls: dict[str, int] = {}
        self._inner = [0]  # time spent in wrapped callees of the call under way

    def wrap(self, name: str, function: Any) -> Any:
        clock, inner = time.perf_counter_ns, self._inner

        def timed(*args: Any, **kwargs: Any) -> Any:
            inner.append(0)
            start = clock()
            try:
                return function(*args, **kwargs)
            finally:
                took = clock() - start
                nested = inner.pop()
                inner[-1] += took
                self.time[name] = self.time.get(name, 0) + took - nested
                self.calls[name] = self.calls.get(name, 0) + 1

        return timed


def profile_robot(robot: str, duration: float = 5.0) -> list[tuple[str, float, float]]:
    """Per physics step [µs] and calls per step of each part of the executor's loop during a
    ``duration`` [s] move at ``--rate max`` (the loop on its thread, as in the fleet)."""
    with SimWorld(robot) as world:
        home = np.array(world.arm_positions())
        room = home + TRAVEL <= world.robot.limits.upper - 0.05
        goal = np.where(room, home + TRAVEL, home - TRAVEL)
        spans = _Spans()
        c = world.client
        for name, label in (
            ("stepSimulation", "stepSimulation (physics)"),
            ("getJointStates", "getJointStates (tracking check, fingers)"),
        ):
            setattr(c, name, spans.wrap(label, getattr(c, name)))
        world._get_joint_states = spans.wrap(  # (the world's own read, straight to PyBullet)
            "getJointStates (tracking check, fingers)", world._get_joint_states
        )
        world.robot.command_arm = spans.wrap(  # type: ignore[method-assign]
            "setJointMotorControlArray (arm command)", world.robot.command_arm
        )
        loop = SimLoop(world, math.inf, lambda: None, lambda: None)
        loop.between_steps.run_pending = spans.wrap(  # type: ignore[method-assign]
            "between steps (queued queries)", loop.between_steps.run_pending
        )
        world.lock.hand_over = spans.wrap("lock hand-over", world.lock.hand_over)  # type: ignore[method-assign]
        world.busy = spans.wrap("busy() (rest detection, per chunk)", world.busy)  # type: ignore[method-assign]
        if world.fingers is not None:
            world.fingers.update = spans.wrap(  # type: ignore[method-assign]
                "fingers.update (stall / arrival)", world.fingers.update
            )
        global DURATION
        saved, DURATION = DURATION, duration
        try:
            trajectory = rest_to_rest(world, goal)
        finally:
            DURATION = saved
        loop.start()
        try:
            with world.lock:  # (the loop stepped at rest meanwhile)
                t0, steps0 = time.perf_counter_ns(), loop.steps
                spans.time.clear()
                spans.calls.clear()
                execution = world.follow_trajectory(trajectory)
            execution.advance = spans.wrap(  # type: ignore[method-assign]
                "trajectory advance (setpoint, tracking check)", execution.advance
            )
            assert execution.wait(60.0), "the move did not end"
            with world.lock:  # between two chunks: the spans and the steps match
                total, steps = time.perf_counter_ns() - t0, loop.steps - steps0
                took, calls = dict(spans.time), dict(spans.calls)
        finally:
            loop.stop()
    rows = [(name, took[name] / steps / 1000, calls[name] / steps) for name in took]
    rows.sort(key=lambda r: -r[1])
    rest = total / steps / 1000 - sum(r[1] for r in rows)
    return [
        *rows,
        ("the rest (loop's own Python, wrappers)", rest, 0.0),
        ("total", total / steps / 1000, 1.0),
    ]


def bench_robot(robot: str, rounds: int) -> dict[str, Any]:
    with SimWorld(robot) as world:
        home = np.array(world.arm_positions())
        room = home + TRAVEL <= world.robot.limits.upper - 0.05
        away = np.where(room, home + TRAVEL, home - TRAVEL)
        executor: list[tuple[float, float]] = []
        bare: list[tuple[float, float]] = []
        for i in range(rounds):  # each round: away, then home; the first loop by turns
            if i % 2 == 0:
                executor.append(executor_round(world, away))
                bare.append(bare_round(world, home))
            else:
                bare.append(bare_round(world, away))
                executor.append(executor_round(world, home))
    e = [statistics.median(r[i] for r in executor) for i in (0, 1)]
    b = [statistics.median(r[i] for r in bare) for i in (0, 1)]
    ratios = [[x[i] / y[i] for x, y in zip(executor, bare, strict=True)] for i in (0, 1)]
    return {
        "robot": robot,
        "rounds": rounds,
        "executor_x_real": e[0],
        "bare_x_real": b[0],
        "ratio": statistics.median(ratios[0]),
        "executor_sim_per_cpu_s": e[1],
        "bare_sim_per_cpu_s": b[1],
        "cpu_ratio": statistics.median(ratios[1]),
        "cpu_ratio_quartiles": statistics.quantiles(ratios[1], n=4) if rounds > 1 else [],
        "executor_all": executor,
        "bare_all": bare,
    }


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--robots", nargs="+", default=["ur10", "baxter"])
    parser.add_argument("--rounds", type=int, default=21)
    parser.add_argument("--duration", type=float, default=DURATION, help="the move [s]")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    parser.add_argument("--profile", action="store_true", help="time the loop's parts instead")
    args = parser.parse_args()
    if args.profile:
        load = os.getloadavg()[0]
        print(f"the executor's loop per physics step, a 5 s move at --rate max (load {load:.2f})")
        for robot in args.robots:
            for name, us, calls in profile_robot(robot):
                print(f"{robot:<8}{name:<48}{us:>8.1f} µs{calls:>6.2f} calls")
        return 0
    set_duration(args.duration)
    results = [bench_robot(r, args.rounds) for r in args.robots]
    print(
        "simulation speed during an arm move, in process, median of rounds: x real time (wall"
        " clock) and simulated s per CPU s (steadier on a loaded machine); bare: the same"
        " physics and motion with nothing else (same run); ratio: the median of the rounds'"
        " own ratios (quartiles of the CPU one in brackets); goal: close to bare"
    )
    print(
        f"{'robot':<8}{'executor':>10}{'bare':>8}{'ratio':>7}"
        f"{'exec/cpu':>10}{'bare/cpu':>10}{'ratio':>7}"
    )
    for r in results:
        quartiles = r["cpu_ratio_quartiles"]
        spread = f" ({quartiles[0]:.2f}–{quartiles[2]:.2f})" if quartiles else ""
        print(
            f"{r['robot']:<8}{r['executor_x_real']:>10.1f}{r['bare_x_real']:>8.1f}"
            f"{r['ratio']:>7.2f}{r['executor_sim_per_cpu_s']:>10.1f}"
            f"{r['bare_sim_per_cpu_s']:>10.1f}{r['cpu_ratio']:>7.2f}{spread}"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

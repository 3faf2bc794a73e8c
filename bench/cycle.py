"""End-to-end benchmark of the example pick-and-place on both robots, through real fleets.

* cycle time in simulated seconds (fleet at real time, so the grabber's own latency counts as
  it would on a real cell) against the time-optimal bound of the same key configurations and
  limits (each motion's minimum rest-to-rest time, no path constraint), motion by motion from
  the joint_states of the run; the dead time between motions; the gripper's own actuation time;
* wall-clock time of the same cycle at ``--rate max``, and simulation speed (× real time);
* success rate and final pose error over N random pick-and-places per robot and seed, run in
  sequence as a cell would (the world is reset once; each trial picks the block where the
  previous one left it and places it at a new random pose on the table).

    python bench/cycle.py [--robots ur10 baxter] [--n 200] [--seeds 7 8] [--random-only]
                          [--json out.json]
"""

from __future__ import annotations

import argparse
import itertools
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

from compose.testing import Fleet  # noqa: E402
from objectgrabber import example_task  # noqa: E402
from objectgrabber import transforms as tf  # noqa: E402
from objectgrabber.bus.session import open_client  # noqa: E402
from objectgrabber.demo import SimClock  # noqa: E402
from objectgrabber.example_task import PICK, PLACE  # noqa: E402
from objectgrabber.sdk import ObjectGrabber, SimClient, TaskFailed, object_pose  # noqa: E402
from objectgrabber.sdk.arm import ArmMotionCommander  # noqa: E402
from objectgrabber.sdk.gripper import GripperClient  # noqa: E402
from objectgrabber.sdk.manip_query import ManipQueryClient  # noqa: E402
from robots.spec import load_robot  # noqa: E402
from schemas.codes import QueryCode  # noqa: E402
from schemas.geometry import Header, PoseStamped  # noqa: E402
from services.cart_move.timing import Limits, minimum_time  # noqa: E402
from services.object_grabber.keyposes import key_poses  # noqa: E402


def key_configuration_bounds(session: Any, fleet: str, robot: str) -> tuple[float, float]:
    """Plan the example's six motions (option 0, chained by q_start) without moving; return the
    sum of their planned durations and of their time-optimal bounds [s]."""
    spec = load_robot(robot)
    limits = Limits.of(spec.arm.velocity_limits, spec.arm.acceleration_limits, spec.arm.jerk_limits)
    arm = ArmMotionCommander(session, fleet)
    manip = ManipQueryClient(session, fleet)
    gripper_id = 1 if robot == "ur10" else 4
    rel = [
        manip.poses(1000, gripper_id, code)[0]
        for code in (
            QueryCode.GET_APPROACH_POSE_TRANSFORMS,
            QueryCode.GET_GRASP_POSE_TRANSFORMS,
            QueryCode.GET_DEPART_POSE_TRANSFORMS,
        )
    ]
    q = arm.get_q_data()
    planned = bound = 0.0
    for obj in (PICK, PLACE):
        poses = key_poses(obj, *rel)
        for i, pose in enumerate((poses.approach, poses.grasp, poses.depart)):
            plan = (
                arm.plan_jspace_path_current_to_cart_gripper_pose(pose, q_start=q)
                if i == 0
                else arm.plan_path_current_to_goal_gripper_pose(pose, q_start=q)
            )
            planned += plan.computed_arrival_time
            bound += minimum_time(q, plan.q_arm, limits)
            q = plan.q_arm
    return planned, bound


def cycle_at_real_time(robot: str, repeats: int = 5) -> dict[str, Any]:
    """The example's grab and drop-off at real time, ``repeats`` times: the median cycle, its
    motion and dead time, against the bound of the same key configurations."""
    runs: list[dict[str, float]] = []
    name = f"cycle-rt-{robot}-{os.getpid()}"
    with Fleet(
        robot, name=name, overrides={"executor.rate": "realtime"}, ready_timeout=120
    ) as fleet:
        session = open_client([fleet.endpoint])
        try:
            sim = SimClient(session, fleet.name)
            clock = SimClock(session, fleet.name)
            stages: list[tuple[float, str]] = []

            def on_feedback(fb: Any) -> None:
                if not stages or stages[-1][1] != fb.stage:
                    stages.append((clock.time, fb.stage))

            grabber = ObjectGrabber(session, fleet.name, feedback=on_feedback)
            for _ in range(repeats):
                sim.reset()
                grabber.move_to_waiting_pose()
                time.sleep(0.3)
                stages.clear()
                t0, w0 = clock.now(), time.monotonic()
                grab = grabber.grab(1000, PICK)
                drop = grabber.dropoff(1000, PLACE)
                t1, w1 = clock.now(), time.monotonic()
                error = pose_error(sim, PLACE)
                runs.append(
                    {
                        "cycle": t1 - t0,
                        "wall": w1 - w0,
                        "planned": grab.computed_move_time + drop.computed_move_time,
                        "position": error[0],
                        "angle": error[1],
                        "actuation": gripper_actuation(stages, t1),
                    }
                )
            clock.close()
            sim.reset()  # the arm back at its waiting pose; the block out of the way of the plans
            sim.set_model_state("toy_block", tf.to_pose(tf.make((0.75, 0.3, 0.7925))))
            time.sleep(0.2)
            _, bound = key_configuration_bounds(session, fleet.name, robot)
        finally:
            session.close()
    median = sorted(runs, key=lambda r: r["cycle"])[len(runs) // 2]
    cycle, planned = median["cycle"], median["planned"]
    return {
        "robot": robot,
        "repeats": repeats,
        "cycle_sim_s": cycle,
        "cycle_sim_s_all": [r["cycle"] for r in runs],
        "cycle_wall_s": median["wall"],
        "real_time_factor": cycle / median["wall"],
        "planned_motion_s": planned,
        "bound_s": bound,
        "motion_ratio": planned / bound if bound else math.nan,
        "dead_time_s": cycle - planned,
        "gripper_actuation_s": median["actuation"],
        "cycle_over_bound_s": cycle - bound,
        "cycle_over_bound_and_actuation_s": cycle - bound - median["actuation"],
        "position_error_mm": median["position"] * 1000,
        "yaw_error_deg": math.degrees(median["angle"]),
    }


#: The grabber's feedback stages during which only the gripper acts (opening before the
#: approach, closing on the object, letting go at the place pose).
GRIPPER_STAGES = ("open", "grasp", "release")


def gripper_actuation(stages: list[tuple[float, str]], end: float) -> float:
    """Simulated time [s] spent in the gripper's own stages, from the grabber's feedback."""
    total = 0.0
    for (t, stage), (t_next, _) in itertools.pairwise([*stages, (end, "")]):
        if stage in GRIPPER_STAGES:
            total += t_next - t
    return total


def pose_error(sim: SimClient, goal: PoseStamped) -> tuple[float, float]:
    """Block position [m] and orientation [rad] error (half-turn symmetry allowed)."""
    block = tf.from_pose(sim.get_model_state("toy_block"))
    target = tf.from_pose(goal.pose)
    angle = tf.rotation_error(block, target)
    return math.dist(block[:3, 3], target[:3, 3]), min(angle, abs(math.pi - angle))


def random_pose(rng: np.random.Generator) -> PoseStamped:
    """A block pose wholly on the table (its top spans |y| <= 0.4565 m, x >= 0.3935 m) and
    within both arms' reach."""
    return object_pose(
        float(rng.uniform(0.50, 0.72)),
        float(rng.uniform(-0.35, -0.05)),
        example_task.BLOCK_Z,
        yaw=float(rng.uniform(-math.pi, math.pi)),
    )


def next_place(rng: np.random.Generator, block: PoseStamped) -> PoseStamped:
    """A random place pose at least 0.12 m from where the block is (the fingers clear it)."""
    place = random_pose(rng)
    while math.dist(block.pose.position.as_list()[:2], place.pose.position.as_list()[:2]) < 0.12:
        place = random_pose(rng)
    return place


def random_trials(robot: str, n: int, seed: int, trace: Path | None = None) -> dict[str, Any]:
    """``n`` pick-and-places in sequence, as a cell would run them: the world is reset once, then
    each trial picks the block where the previous one left it (its pose in the simulator) and
    places it at a new random pose. Success rate, pose errors, the block's shift in the fingers
    between the pick pose and the lift, wall clock."""
    rng = np.random.default_rng(seed)
    ok = precise = 0
    failures: dict[str, int] = {}
    errors_mm: list[float] = []
    errors_deg: list[float] = []
    wall: list[float] = []
    speed: list[float] = []
    misses: list[dict[str, Any]] = []
    name = f"cycle-{robot}-{os.getpid()}"
    with Fleet(robot, name=name, overrides={"executor.rate": "max"}, ready_timeout=120) as fleet:
        session = open_client([fleet.endpoint])
        try:
            sim = SimClient(session, fleet.name)
            grabber = ObjectGrabber(session, fleet.name)
            gripper = GripperClient(session, fleet.name)
            clock = SimClock(session, fleet.name)
            sim.reset()
            first = tf.from_pose(random_pose(rng).pose)
            first[2, 3] = 0.7925
            sim.set_model_state("toy_block", tf.to_pose(first))
            time.sleep(0.05)
            for trial in range(n):
                pick = PoseStamped(sim.get_model_state("toy_block"), Header("world"))
                place = next_place(rng, pick)
                started, sim0 = time.monotonic(), clock.now()
                stage = "grab"
                try:
                    grabber.grab(1000, pick)
                    lifted = shift_in_hand(sim, pick)
                    stage = "dropoff"
                    grabber.dropoff(1000, place)
                except TaskFailed as exc:
                    failures[exc.name] = failures.get(exc.name, 0) + 1
                    misses.append(
                        {"trial": trial, "task": stage, "failure": exc.name, "message": str(exc)}
                    )
                    if not recover(grabber, gripper, rng, pick):
                        break
                    continue
                elapsed = time.monotonic() - started
                wall.append(elapsed)
                speed.append((clock.now() - sim0) / elapsed)
                position, angle = pose_error(sim, place)
                errors_mm.append(position * 1000)
                errors_deg.append(math.degrees(angle))
                if position <= 0.002 and angle <= math.radians(1):
                    precise += 1
                else:
                    misses.append(
                        {
                            "trial": trial,
                            "error_mm": round(position * 1000, 2),
                            "error_deg": round(math.degrees(angle), 2),
                            "lift_shift_mm": round(lifted[0] * 1000, 2),
                            "lift_shift_deg": round(math.degrees(lifted[1]), 2),
                        }
                    )
                if trace is not None:
                    record = {
                        "robot": robot,
                        "seed": seed,
                        "trial": trial,
                        "pick": pick.pose.position.as_list(),
                        "place": place.pose.position.as_list(),
                        "error_mm": position * 1000,
                        "error_deg": math.degrees(angle),
                        "lift_shift_mm": lifted[0] * 1000,
                        "lift_shift_deg": math.degrees(lifted[1]),
                    }
                    with trace.open("a") as f:
                        f.write(json.dumps(record) + "\n")
                if position <= 0.01 and angle <= math.radians(3):
                    ok += 1
                else:
                    failures["pose error"] = failures.get("pose error", 0) + 1
            clock.close()
        finally:
            session.close()
    return {
        "robot": robot,
        "trials": n,
        "seed": seed,
        "in_sequence": True,
        "success_rate": ok / n,
        "precise_rate": precise / n,
        "failures": failures,
        "misses": misses,
        "position_error_mm_median": statistics.median(errors_mm) if errors_mm else math.nan,
        "position_error_mm_p95": percentile(errors_mm, 95),
        "position_error_mm_max": max(errors_mm, default=math.nan),
        "yaw_error_deg_median": statistics.median(errors_deg) if errors_deg else math.nan,
        "yaw_error_deg_p95": percentile(errors_deg, 95),
        "yaw_error_deg_max": max(errors_deg, default=math.nan),
        "wall_s_median": statistics.median(wall) if wall else math.nan,
        "sim_speed_median": statistics.median(speed) if speed else math.nan,
    }


def percentile(values: list[float], q: float) -> float:
    """The ``q``-th percentile of ``values`` (nan if empty)."""
    return float(np.percentile(values, q)) if values else math.nan


def shift_in_hand(sim: SimClient, pick: PoseStamped) -> tuple[float, float]:
    """After a grab (the arm at rest at its depart pose, straight above the pick pose): how far
    the block moved in the fingers, horizontally [m] and about the vertical [rad]."""
    block = tf.from_pose(sim.get_model_state("toy_block"))
    target = tf.from_pose(pick.pose)
    angle = tf.rotation_error(block, target)
    return math.dist(block[:2, 3], target[:2, 3]), min(angle, abs(math.pi - angle))


def recover(
    grabber: ObjectGrabber, gripper: GripperClient, rng: np.random.Generator, pick: PoseStamped
) -> bool:
    """After a failed task, as a cell would: still holding the block, drop it off at another
    random pose (up to 3 tries); then back to the waiting pose. False if that fails too."""
    for _ in range(3):
        if not gripper.holding():
            break
        try:
            grabber.dropoff(1000, next_place(rng, pick))
        except TaskFailed:
            continue
    try:
        grabber.move_to_waiting_pose()
    except TaskFailed:
        return False
    return not gripper.holding()


def print_report(cycles: list[dict[str, Any]], trials: list[dict[str, Any]]) -> None:
    if cycles:
        print("example grab + drop-off (fleet at real time; simulated seconds; median of the runs)")
        print(
            f"{'robot':<8}{'cycle':>8}{'planned':>8}{'bound':>8}{'ratio':>7}{'dead':>7}"
            f"{'c-bound':>8}{'grip':>7}{'c-b-grip':>9}{'err mm':>8}{'err deg':>8}{'wall':>7}"
            f"{'rtf':>6}   goals: ratio <= 1.15; c-b-grip (cycle - bound - gripper actuation)"
            " <= 0.3; wall: the same cycle in wall-clock s; rtf: simulated / wall-clock time"
        )
        for c in cycles:
            print(
                f"{c['robot']:<8}{c['cycle_sim_s']:>8.3f}{c['planned_motion_s']:>8.3f}"
                f"{c['bound_s']:>8.3f}{c['motion_ratio']:>7.3f}{c['dead_time_s']:>7.3f}"
                f"{c['cycle_over_bound_s']:>8.3f}{c['gripper_actuation_s']:>7.3f}"
                f"{c['cycle_over_bound_and_actuation_s']:>9.3f}{c['position_error_mm']:>8.2f}"
                f"{c['yaw_error_deg']:>8.2f}{c['cycle_wall_s']:>7.3f}{c['real_time_factor']:>6.2f}"
            )
        print()
    print("random poses in sequence, no reset between trials (fleet at --rate max)")
    print(
        f"{'robot':<8}{'seed':>5}{'trials':>7}{'success':>9}{'precise':>9}{'mm med':>8}"
        f"{'mm p95':>8}{'mm max':>8}{'deg med':>8}{'deg p95':>8}{'deg max':>8}{'wall s':>8}"
        f"{'x real':>8}   success: <= 1 cm, 3 deg (the tests' tolerance);"
        " precise: <= 2 mm, 1 deg, goal >= 99 % over >= 200 in sequence, every seed"
    )
    for t in trials:
        print(
            f"{t['robot']:<8}{t['seed']:>5}{t['trials']:>7}{t['success_rate'] * 100:>8.1f}%"
            f"{t['precise_rate'] * 100:>8.1f}%"
            f"{t['position_error_mm_median']:>8.2f}{t['position_error_mm_p95']:>8.2f}"
            f"{t['position_error_mm_max']:>8.2f}{t['yaw_error_deg_median']:>8.2f}"
            f"{t['yaw_error_deg_p95']:>8.2f}{t['yaw_error_deg_max']:>8.2f}"
            f"{t['wall_s_median']:>8.2f}{t['sim_speed_median']:>8.1f}"
            + (f"   failures: {t['failures']}" if t["failures"] else "")
        )
        for miss in t["misses"]:
            print(f"{'':<8}  miss {miss}")


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--robots", nargs="+", default=["ur10", "baxter"])
    parser.add_argument(
        "--n", type=int, default=200, help="random trials in sequence per robot and seed"
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[7, 8])
    parser.add_argument("--repeats", type=int, default=5, help="cycles at real time per robot")
    parser.add_argument(
        "--random-only", action="store_true", help="skip the real-time cycles (precision only)"
    )
    parser.add_argument("--json", help="also write the figures to this JSON file")
    parser.add_argument("--trace", type=Path, help="append one JSON line per random trial here")
    args = parser.parse_args()
    cycles = [] if args.random_only else [cycle_at_real_time(r, args.repeats) for r in args.robots]
    trials = (
        [random_trials(r, args.n, s, args.trace) for r in args.robots for s in args.seeds]
        if args.n
        else []
    )
    print_report(cycles, trials)
    if args.json:
        Path(args.json).write_text(json.dumps({"cycle": cycles, "random": trials}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

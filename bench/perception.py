"""Perception benchmark: the depth camera and object_finder on both robots' worlds, against the
simulator's ground truth.

* ≥ 100 random single-block scenes per robot: found rate, position and yaw error (median, p95,
  max), false positives (anything else reported), latency of a request (render = a
  ``camera/depth`` call alone, fit = the rest of an ``object_finder`` call);
* cluttered scenes (two blocks and a can apart) and touching ones (a second block side by side,
  the can against an end): the same figures over every object, and the latency split the same
  way (render, fit, the fit's CPU in this process);
* baseline, from the same depth images: the plain fit of the block's visible top face (centroid
  and principal axis of its points) without the model fit; ratios are finder / baseline.

    python bench/perception.py [--robots ur10 baxter] [--n 100] [--clutter 30] [--json out.json]
        [--seed S] [--save DIR]

``--save DIR`` records every scene (depth image, camera info, joint state, the models' true poses)
for ``bench/perception_replay.py``, which profiles and scores the finder on them in process.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

# one BLAS thread before numpy loads, as in the service (services/object_finder/__init__.py):
# the in-process fit's CPU time would count a spinning second thread
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import msgspec
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from bus import free_port  # noqa: E402

import services.object_finder  # noqa: E402, F401  (one BLAS thread, as in the service)
from objectgrabber import transforms as tf  # noqa: E402
from objectgrabber.bus.session import open_client  # noqa: E402
from objectgrabber.bus.subscriber import LatestSubscriber  # noqa: E402
from objectgrabber.sdk import ObjectFinder, SimClient  # noqa: E402
from robots.catalogue import load_object_catalogue  # noqa: E402
from robots.spec import load_robot  # noqa: E402
from schemas import keys  # noqa: E402
from schemas.camera import CameraInfo, DepthImage  # noqa: E402
from schemas.geometry import Pose  # noqa: E402
from schemas.object_finder import FoundObject  # noqa: E402
from schemas.sim import SpawnModel  # noqa: E402
from schemas.trajectory import JointState  # noqa: E402
from services.object_finder.cloud import camera_key, point_cloud  # noqa: E402
from services.object_finder.clusters import WARM_UP  # noqa: E402
from services.object_finder.config import load_config  # noqa: E402
from services.object_finder.finder import ObjectFinder as LocalFinder  # noqa: E402
from services.object_finder.self_filter import SelfFilter  # noqa: E402
from services.object_finder.surface import find_surface  # noqa: E402

TABLE_TOP = 0.775  # [m]
BLOCK = (0.2, 0.035, 0.035)  # [m]
CAN = (0.066, 0.122)  # [m] diameter, height
BLOCK_Z = TABLE_TOP + BLOCK[2] / 2
CAN_Z = TABLE_TOP + CAN[1] / 2
#: A reported object farther than this from every model of its kind is a false positive [m].
MATCH_RADIUS = 0.02
GOALS = {"found": 0.99, "pos_p95": 0.002, "yaw_p95": 1.0, "touch_pos": 0.005, "touch_yaw": 3.0}
LATENCY_GOAL = 0.150  # [s]
#: object_finder's method in this process, to time its CPU on the benchmark's images.
LOCAL = LocalFinder(load_object_catalogue(), load_config())
for _module in WARM_UP:  # as the service does once ready: the first timed fit imports none
    importlib.import_module(_module)


class Recorded(msgspec.Struct):
    """One benchmark scene as the finder saw it, and the truth (``--save``)."""

    kind: str  # "single", "clutter" or "touching"
    robot: str
    info: CameraInfo
    image: DepthImage
    state: JointState
    truth: dict[str, Pose]


#: Where ``--save`` records the scenes (None: nowhere).
SAVE: list[Path] = []


def record(
    kind: str, cell: Cell, info: CameraInfo, image: DepthImage, truth: dict[str, Pose]
) -> None:
    """Write one scene to the ``--save`` directory, if any."""
    if not SAVE:
        return
    state = cell.joint_states.take()
    assert state is not None, "no joint_states"
    name = f"{cell.robot}-{kind}-{len(list(SAVE[0].glob(f'{cell.robot}-{kind}-*'))):03d}.msgpack"
    scene = Recorded(kind, cell.robot, info, image, state, truth)
    (SAVE[0] / name).write_bytes(msgspec.msgpack.encode(scene))


def yaw_of(pose: Pose) -> float:
    q = pose.orientation
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2))


def wrap(angle: float, period: float) -> float:
    """|angle| folded into [0, period / 2] [rad]."""
    return abs((angle + period / 2) % period - period / 2)


class Cell:
    """A router, an executor (--rate max) and object_finder for one robot."""

    def __init__(self, robot: str) -> None:
        self.robot = robot
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        base = [sys.executable, "-m"]
        fleet = ["--fleet", robot, "--connect", self.endpoint]
        self.procs = [
            subprocess.Popen(
                [*base, "objectgrabber.cli.main", "router", "--listen", self.endpoint],
                stdout=subprocess.DEVNULL,
                cwd=ROOT,
            )
        ]
        try:
            self.session = self._connect()
            for module, extra in (
                ("services.executor", ["--rate", "max"]),
                ("services.object_finder", []),
            ):
                self.procs.append(
                    subprocess.Popen(
                        [*base, module, *fleet, *extra], cwd=ROOT, stderr=subprocess.DEVNULL
                    )
                )
                self._wait(module.rsplit(".", 1)[1])
        except BaseException:
            self.close()
            raise
        self.sim = SimClient(self.session, robot)
        self.finder = ObjectFinder(self.session, robot, timeout=20.0)
        self.joint_states = LatestSubscriber(
            self.session, f"grabber/{robot}/{keys.JOINT_STATES}", JointState
        )
        self.robot_filter = SelfFilter(load_robot(robot), load_config().self_filter.margin)
        self.robot_filter.build()

    def _connect(self) -> Any:
        deadline = time.monotonic() + 10
        while True:
            try:
                return open_client([self.endpoint])
            except Exception:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)

    def _wait(self, service: str, timeout: float = 120.0) -> None:
        deadline = time.monotonic() + timeout
        key = f"grabber/{self.robot}/{service}"
        while not [r for r in self.session.liveliness().get(key, timeout=1) if r.ok]:
            if time.monotonic() > deadline:
                raise RuntimeError(f"{service} did not start in {timeout} s")
            time.sleep(0.1)

    def place(self, name: str, shape: str, x: float, y: float, yaw: float) -> None:
        """Put (spawning if needed) a block or a can at rest on the table."""
        size, z, mass = (BLOCK, BLOCK_Z, 0.1) if shape == "box" else (CAN, CAN_Z, 0.39)
        pose = tf.yaw_pose(x, y, z, yaw)
        if name in self.sim.list_models():
            self.sim.set_model_state(name, pose)
        else:
            self.sim.spawn_model(SpawnModel(name, shape, list(size), mass, pose))  # type: ignore[arg-type]

    def settle(self, names: list[str], timeout: float = 10.0) -> None:
        """Wait until the models stop moving (two reads 50 ms apart within 0.1 mm and
        0.1 mrad): the image and the truth must show the same scene."""
        deadline = time.monotonic() + timeout
        last = self._poses(names)
        while time.monotonic() < deadline:
            time.sleep(0.05)
            now = self._poses(names)
            if np.abs(now - last).max() < 1e-4:
                return
            last = now
        raise RuntimeError(f"{names} still moving after {timeout} s")

    def _poses(self, names: list[str]) -> np.ndarray:
        states = self.sim.get_model_states(names)
        return np.array([[*states[n].position.as_list(), yaw_of(states[n])] for n in names])

    def hide(self, *names: str) -> None:
        """Move models off the table, out of the camera's view."""
        for k, name in enumerate(names):
            if name in self.sim.list_models():
                self.sim.set_model_state(name, tf.yaw_pose(-1.5, -1.0 - 0.3 * k, 0.1, 0.0))

    def close(self) -> None:
        if hasattr(self, "joint_states"):
            self.joint_states.close()
        if hasattr(self, "session"):
            self.session.close()
        for proc in reversed(self.procs):
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def fit_cpu(cell: Cell, info: CameraInfo, image: DepthImage) -> float:
    """CPU time [s] of object_finder's work on one image in this process (point cloud, the
    robot self-filter at the newest joint state and a find of everything, the surface kept
    between images as the service does): the fit's cost without the waiting a loaded machine
    adds."""
    state = cell.joint_states.take()
    assert state is not None, "no joint_states"
    start = time.thread_time()  # this thread's: not the Zenoh threads the process also runs
    eye = info.pose.pose.position
    LOCAL.find(
        point_cloud(image, info),
        0,
        eye=np.array([eye.x, eye.y, eye.z]),
        view=camera_key(info),
        robot=lambda points: cell.robot_filter.robot_points(points, state),
    )
    return time.thread_time() - start


def baseline_block(cell: Cell, truth: Pose) -> tuple[Pose | None, float, float]:
    """The plain top-face fit: the centroid and principal axis of the points at the block's top
    height over the surface; its time [s] after the depth image arrived; and the finder's CPU
    time on the same image (:func:`fit_cpu`). ``truth``: the block's true pose, recorded with
    the image (``--save``)."""
    info = cell.finder.camera_info()
    image = cell.finder.depth_image()
    record("single", cell, info, image, {"toy_block": truth})
    cpu = fit_cpu(cell, info, image)
    start = time.perf_counter()
    points = point_cloud(image, info)
    surface = find_surface(points, load_config().surface)
    if surface is None:
        return None, time.perf_counter() - start, cpu
    h = surface.heights(points)
    top = points[(np.abs(h - BLOCK[2]) < 0.008) & surface.over(points[:, :2])]
    if len(top) < 10:
        return None, time.perf_counter() - start, cpu
    centre = top[:, :2].mean(axis=0)
    _, _, axes = np.linalg.svd(top[:, :2] - centre, full_matrices=False)
    yaw = math.atan2(axes[0][1], axes[0][0])
    x, y = (float(v) for v in centre)
    pose = tf.yaw_pose(x, y, surface.height + BLOCK[2] / 2, yaw)
    return pose, time.perf_counter() - start, cpu


def single_scenes(cell: Cell, n: int, rng: np.random.Generator) -> dict[str, Any]:
    """Random single-block scenes: errors, false positives, latency; and the baseline's."""
    found, fp, pos, yaw, render, fit = 0, 0, [], [], [], []
    base_pos, base_yaw, base_time, fit_cpus = [], [], [], []
    for _ in range(n):
        x, y, a = rng.uniform(0.5, 0.85), rng.uniform(-0.34, 0.1), rng.uniform(-math.pi, math.pi)
        cell.sim.set_model_state("toy_block", tf.yaw_pose(x, y, BLOCK_Z, a))
        t0 = time.perf_counter()
        cell.finder.depth_image()
        t1 = time.perf_counter()
        reply = cell.finder.find(0)
        t2 = time.perf_counter()
        render.append(t1 - t0)
        fit.append((t2 - t1) - (t1 - t0))
        truth = cell.sim.get_model_state("toy_block")
        true_xyz = np.array(truth.position.as_list())
        best = None
        for obj in reply.objects:
            d = float(np.linalg.norm(np.array(obj.object_pose.pose.position.as_list()) - true_xyz))
            if obj.object_id == 1000 and d < MATCH_RADIUS and best is None:
                best = obj
            else:
                fp += 1
        if best is not None:
            found += 1
            pose = best.object_pose.pose
            pos.append(float(np.linalg.norm(np.array(pose.position.as_list()) - true_xyz)))
            yaw.append(math.degrees(wrap(yaw_of(pose) - yaw_of(truth), math.pi)))
        guess, seconds, cpu = baseline_block(cell, truth)
        base_time.append(seconds)
        fit_cpus.append(cpu)
        if guess is not None:
            base_pos.append(float(np.linalg.norm(np.array(guess.position.as_list()) - true_xyz)))
            base_yaw.append(math.degrees(wrap(yaw_of(guess) - yaw_of(truth), math.pi)))
    return {
        "scenes": n,
        "found_rate": found / n,
        "false_positives": fp,
        "position_m": summary(pos),
        "yaw_deg": summary(yaw),
        "render_s": summary(render),
        "fit_s": summary(fit),
        "request_s": summary([r + f for r, f in zip(render, fit, strict=True)]),
        "fit_cpu_s": summary(fit_cpus),
        "baseline": {
            "position_m": summary(base_pos),
            "yaw_deg": summary(base_yaw),
            "fit_s": summary(base_time),
        },
    }


def clutter_scenes(cell: Cell, n: int, touching: bool, rng: np.random.Generator) -> dict[str, Any]:
    """Two blocks and a can, apart or touching: errors over every object, false positives."""
    expected, found, fp, pos, yaw, request = 0, 0, 0, [], [], []
    render, fit, fit_cpus = [], [], []
    for _ in range(n):
        x, y, a = rng.uniform(0.55, 0.8), rng.uniform(-0.28, 0.05), rng.uniform(-math.pi, math.pi)
        c, s = math.cos(a), math.sin(a)
        if touching:  # side by side, shifted along; the can against one end (+x or -x)
            along, turn = rng.uniform(-0.08, 0.08), rng.uniform(-0.03, 0.03)
            # apart by the width, and by what the turn swings a corner in (sim/spawn_model
            # refuses blocks sunk into each other); 0.5 mm more
            gap = BLOCK[1] + BLOCK[0] / 2 * abs(math.sin(turn)) + 0.0005
            b = (x - s * gap + c * along, y + c * gap + s * along, a + turn)
            end = 0.1 + CAN[0] / 2 + 0.0002
            side = 1.0 if rng.random() < 0.5 else -1.0
            can = (x + side * c * end, y + side * s * end)
            if math.dist(can, b[:2]) < 0.14:  # the can would hit the second block: other end
                can = (x - side * c * end, y - side * s * end)
        else:
            while True:
                b = (rng.uniform(0.5, 0.85), rng.uniform(-0.34, 0.1), rng.uniform(-3.1, 3.1))
                can = (rng.uniform(0.5, 0.85), rng.uniform(-0.34, 0.1))
                if (
                    math.dist(b[:2], (x, y)) > 0.23
                    and math.dist(can, (x, y)) > 0.15
                    and math.dist(can, b[:2]) > 0.15
                ):
                    break
        cell.hide("toy_block", "block_b", "can")  # off the table: no collision with the last
        cell.place("toy_block", "box", x, y, a)
        cell.place("block_b", "box", *b)
        cell.place("can", "cylinder", *can, 0.0)
        cell.settle(["toy_block", "block_b", "can"])
        t0 = time.perf_counter()
        image = cell.finder.depth_image()
        t1 = time.perf_counter()
        reply = cell.finder.find(0)
        t2 = time.perf_counter()
        request.append(t2 - t1)
        render.append(t1 - t0)
        fit.append((t2 - t1) - (t1 - t0))
        info = cell.finder.camera_info()
        fit_cpus.append(fit_cpu(cell, info, image))
        truth = cell.sim.get_model_states(["toy_block", "block_b", "can"])
        record("touching" if touching else "clutter", cell, info, image, truth)
        expected += 3
        hits, wrong, errors, turns = score(reply.objects, truth)
        found, fp = found + hits, fp + wrong
        pos += errors
        yaw += turns
    cell.hide("block_b", "can")
    return {
        "scenes": n,
        "objects": expected,
        "found_rate": found / expected,
        "false_positives": fp,
        "position_m": summary(pos),
        "yaw_deg": summary(yaw),
        "request_s": summary(request),
        "render_s": summary(render),
        "fit_s": summary(fit),
        "fit_cpu_s": summary(fit_cpus),
    }


def score(
    objects: list[FoundObject], truth: dict[str, Pose]
) -> tuple[int, int, list[float], list[float]]:
    """What a reply's ``objects`` got right of the models' ``truth`` (name: pose; "can" the can,
    every other a block): how many it found, its false positives (farther than MATCH_RADIUS
    from every model of the kind, or a model found twice), the position errors [m] and the
    blocks' yaw errors [deg] folded by their symmetry."""
    found, fp, pos, yaw = 0, 0, [], []
    claimed: set[str] = set()
    for obj in objects:
        kinds = [k for k in truth if (k == "can") == (obj.object_id == 1001)]
        if not kinds:
            fp += 1
            continue
        seen = np.array(obj.object_pose.pose.position.as_list())
        name = min(kinds, key=lambda k: np.linalg.norm(seen - truth[k].position.as_list()))
        d = float(np.linalg.norm(seen - truth[name].position.as_list()))
        if d > MATCH_RADIUS or name in claimed:
            fp += 1
            continue
        claimed.add(name)
        found += 1
        pos.append(d)
        if name != "can":
            yaw.append(
                math.degrees(wrap(yaw_of(obj.object_pose.pose) - yaw_of(truth[name]), math.pi))
            )
    return found, fp, pos, yaw


def summary(values: list[float]) -> dict[str, float]:
    if not values:
        return {"median": math.nan, "p95": math.nan, "max": math.nan}
    arr = np.array(values)
    return {
        "median": float(np.median(arr)),
        "p95": float(np.percentile(arr, 95)),
        "max": float(arr.max()),
    }


def print_robot(robot: str, fig: dict[str, Any]) -> None:
    single, base = fig["single"], fig["single"]["baseline"]
    rows = [
        ("scene", "found", "FP", "pos med/p95/max [mm]", "yaw med/p95/max [deg]", "goal"),
        _row("single block", single, "≥99 %, ≤2 mm, ≤1° p95"),
        _row(
            "  baseline (top-face PCA)", {**base, "found_rate": math.nan, "false_positives": 0}, ""
        ),
        _row("clutter (2 blocks + can)", fig["clutter"], "no FP"),
        _row("touching", fig["touching"], "≤5 mm, ≤3° p95"),
    ]
    load = fig["load_average"]
    print(f"\n{robot} (load average {load[0]:.1f} / {load[1]:.1f} at start / end, 2 cores)")
    for r in rows:
        print(f"  {r[0]:<27} {r[1]:>6} {r[2]:>3}  {r[3]:<22} {r[4]:<22} {r[5]}")
    ratio_pos = single["position_m"]["p95"] / base["position_m"]["p95"]
    ratio_yaw = single["yaw_deg"]["p95"] / base["yaw_deg"]["p95"]
    print(f"  ratio finder / baseline at p95: position {ratio_pos:.2f}, yaw {ratio_yaw:.2f}")
    lat = [
        ("render (camera/depth call)", single["render_s"]),
        ("fit (object_finder call - render)", single["fit_s"]),
        ("fit, CPU time in process", single["fit_cpu_s"]),
        ("object_finder request, single", single["request_s"]),
        ("object_finder request, clutter", fig["clutter"]["request_s"]),
        ("  clutter: render", fig["clutter"]["render_s"]),
        ("  clutter: fit (request - render)", fig["clutter"]["fit_s"]),
        ("  clutter: fit, CPU time in process", fig["clutter"]["fit_cpu_s"]),
        ("object_finder request, touching", fig["touching"]["request_s"]),
        ("  touching: fit, CPU time in process", fig["touching"]["fit_cpu_s"]),
        ("baseline fit after the image", base["fit_s"]),
    ]
    goal = f"goal ≤ {LATENCY_GOAL * 1000:.0f} ms a request"
    print(f"  {'latency':<36} {'median':>8} {'p95':>8} {'max':>8}   {goal}")
    for name, s in lat:
        ms = [f"{s[k] * 1e3:>6.0f}ms" for k in ("median", "p95", "max")]
        print(f"  {name:<36} {' '.join(ms)}")


def _row(name: str, fig: dict[str, Any], goal: str) -> tuple[str, ...]:
    p, y = fig["position_m"], fig["yaw_deg"]
    found = "-" if math.isnan(fig["found_rate"]) else f"{100 * fig['found_rate']:.1f}%"
    return (
        name,
        found,
        str(fig["false_positives"]),
        f"{p['median'] * 1e3:.2f}/{p['p95'] * 1e3:.2f}/{p['max'] * 1e3:.2f}",
        f"{y['median']:.2f}/{y['p95']:.2f}/{y['max']:.2f}",
        goal,
    )


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--robots", nargs="+", default=["ur10", "baxter"])
    parser.add_argument("--n", type=int, default=100, help="single-block scenes per robot")
    parser.add_argument("--clutter", type=int, default=30, help="cluttered and touching scenes")
    parser.add_argument("--seed", type=int, default=18)
    parser.add_argument("--json", help="also write the figures to this JSON file")
    parser.add_argument("--save", type=Path, help="record every scene here (for replays)")
    args = parser.parse_args()
    if args.save:
        args.save.mkdir(parents=True, exist_ok=True)
        SAVE.append(args.save)
    figures: dict[str, Any] = {}
    for robot in args.robots:
        rng = np.random.default_rng(args.seed)
        cell = Cell(robot)
        load = os.getloadavg()[0]
        try:
            figures[robot] = {
                "single": single_scenes(cell, args.n, rng),
                "clutter": clutter_scenes(cell, args.clutter, False, rng),
                "touching": clutter_scenes(cell, args.clutter, True, rng),
            }
            figures[robot]["load_average"] = [load, os.getloadavg()[0]]
        finally:
            cell.close()
        print_robot(robot, figures[robot])
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Replay scenes recorded by ``bench/perception.py --save DIR`` through object_finder's method in
this process: accuracy against the recorded truth (the benchmark's rules), and the CPU time of
each stage (this thread's, load-proof).

    python bench/perception_replay.py DIR [DIR ...] [--kinds touching clutter] [--repeat 3]

The stages are timed inclusively (a stage's time holds the stages it calls): the point cloud,
the surface and the resting points (``_locate``), the self-filter, free space (``_free``), the
template search (``search``, and ``placements`` within it, per yaw searched), the 3D fit
(``_fit``), and the whole ``find``.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import msgspec
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from perception import GOALS, Recorded, score, summary, yaw_of  # noqa: E402

from robots.catalogue import load_object_catalogue  # noqa: E402
from robots.spec import load_robot  # noqa: E402
from services.object_finder import cloud, finder, search  # noqa: E402
from services.object_finder.config import DEFAULT_CONFIG, load_config  # noqa: E402
from services.object_finder.self_filter import SelfFilter  # noqa: E402

#: CPU seconds per stage, summed over the current request.
SPENT: dict[str, float] = defaultdict(float)
#: How many times each stage ran in the current request.
CALLS: dict[str, int] = defaultdict(int)


def timed(name: str, function: Callable[..., Any]) -> Callable[..., Any]:
    """``function`` adding its CPU time [s] to :data:`SPENT` under ``name``."""

    @functools.wraps(function)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.thread_time()
        try:
            return function(*args, **kwargs)
        finally:
            SPENT[name] += time.thread_time() - start
            CALLS[name] += 1

    return wrapper


def instrument() -> None:
    """Wrap the finder's stages (module functions where the finder looks them up)."""
    finder.find_surface = timed("surface fit", finder.find_surface)
    finder.search = timed("search (template)", finder.search)
    finder.clusters = timed("clusters", finder.clusters)
    finder.cells = timed("cells", finder.cells)
    search.placements = timed("  placements", search.placements)
    # the yaws evaluated (where the search evaluates them in one place)
    evaluate = getattr(search, "_evaluate", None)
    if evaluate is not None:

        def counted(*args: Any, **kwargs: Any) -> Any:
            CALLS["  yaws evaluated"] += len(args[4])
            return evaluate(*args, **kwargs)

        search._evaluate = counted
    cls = finder.ObjectFinder
    for method, name in (
        ("_locate", "locate (surface + resting)"),
        ("_resting_points", "  resting points"),
        ("_without_robot", "self-filter"),
        ("_free", "free space"),
        ("_match", "match (all below)"),
        ("_fit", "3D fit"),
        ("_floating", "floating check"),
        ("_near", "near (through)"),
        ("_below", "below the surface"),
        ("_nearby", "nearby"),
    ):
        if hasattr(cls, method):
            setattr(cls, method, timed(name, getattr(cls, method)))


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("dirs", nargs="+", type=Path)
    parser.add_argument("--kinds", nargs="+", default=["single", "clutter", "touching"])
    parser.add_argument("--repeat", type=int, default=1, help="runs of each scene (CPU: least)")
    parser.add_argument("--no-profile", action="store_true", help="time the find only")
    parser.add_argument("--worst", type=int, default=0, help="list the N worst scenes")
    parser.add_argument("--dump", type=Path, help="write every reply's objects here (JSON)")
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="finder.toml to use")
    args = parser.parse_args()
    if not args.no_profile:
        instrument()
    config = load_config(args.config)
    filters: dict[str, SelfFilter] = {}
    finders: dict[str, finder.ObjectFinder] = {}
    decoder = msgspec.msgpack.Decoder(Recorded)
    rows: dict[tuple[str, str], dict[str, Any]] = {}
    worst: list[tuple[float, str, str]] = []
    dump: dict[str, list[list[float]]] = {}
    for path in sorted(p for d in args.dirs for p in d.glob("*.msgpack")):
        scene = decoder.decode(path.read_bytes())
        if scene.kind not in args.kinds:
            continue
        if scene.robot not in filters:
            filters[scene.robot] = SelfFilter(load_robot(scene.robot), config.self_filter.margin)
            filters[scene.robot].build()
        robot = filters[scene.robot]
        row = rows.setdefault(
            (scene.robot, scene.kind),
            {"n": 0, "exp": 0, "found": 0, "fp": 0, "pos": [], "yaw": [], "cpu": [], "st": []},
        )
        state = scene.state
        eye = scene.info.pose.pose.position
        if scene.robot not in finders:
            # as the service: the surface is kept between requests of the same view, fitted
            # here once on the robot's first scene
            finders[scene.robot] = finder.ObjectFinder(load_object_catalogue(), config)
            finders[scene.robot].find(
                cloud.point_cloud(scene.image, scene.info), 1002, view=cloud.camera_key(scene.info)
            )
        local = finders[scene.robot]
        best: float = math.inf
        stages: dict[str, tuple[float, int]] = {}
        for _ in range(args.repeat):
            SPENT.clear()
            CALLS.clear()
            start = time.thread_time()
            points = cloud.point_cloud(scene.image, scene.info)
            SPENT["point cloud"] += time.thread_time() - start
            reply = local.find(
                points,
                0,
                eye=np.array([eye.x, eye.y, eye.z]),
                view=cloud.camera_key(scene.info),
                robot=functools.partial(robot.robot_points, state=state),
            )
            cpu = time.thread_time() - start
            if cpu < best:
                best = cpu
                stages = {k: (SPENT[k], CALLS[k]) for k in set(SPENT) | set(CALLS)}
        expected = len(scene.truth)
        found, fp, pos, yaw = score(reply.objects, scene.truth)
        dump[path.name] = [
            [o.object_id, *o.object_pose.pose.position.as_list(), yaw_of(o.object_pose.pose)]
            for o in reply.objects
        ]
        row["n"] += 1
        row["exp"] += expected
        row["found"] += found
        row["fp"] += fp
        row["pos"] += pos
        row["yaw"] += yaw
        row["cpu"].append(best)
        row["st"].append(stages)
        worst.append(
            (
                max([0.0, *pos]) * 1e3 + (10.0 if found < expected or fp else 0.0),
                path.name,
                reply.message,
            )
        )
    print(f"load average {os.getloadavg()[0]:.2f}; CPU: this thread's, least of {args.repeat}")
    print(
        f"{'robot/kind':<18} {'n':>3} {'found':>7} {'FP':>3} {'pos p95/max mm':>15} "
        f"{'yaw p95/max deg':>16} {'CPU med/p95/max ms':>20}"
    )
    for (robot_name, kind), r in sorted(rows.items()):
        p, y, c = summary(r["pos"]), summary(r["yaw"]), summary(r["cpu"])
        print(
            f"{robot_name + '/' + kind:<18} {r['n']:>3} {100 * r['found'] / r['exp']:>6.1f}% "
            f"{r['fp']:>3} {p['p95'] * 1e3:>7.2f}/{p['max'] * 1e3:<7.2f} "
            f"{y['p95']:>7.2f}/{y['max']:<8.2f} "
            f"{c['median'] * 1e3:>6.1f}/{c['p95'] * 1e3:>6.1f}/{c['max'] * 1e3:>6.1f}"
        )
    if not args.no_profile:
        for (robot_name, kind), r in sorted(rows.items()):
            print(f"\n{robot_name}/{kind}: CPU per request by stage (mean ms, calls per request)")
            names = sorted({k for st in r["st"] for k in st}, key=lambda k: k)
            for name in names:
                ms = np.mean([st.get(name, (0.0, 0))[0] for st in r["st"]]) * 1e3
                calls = np.mean([st.get(name, (0.0, 0))[1] for st in r["st"]])
                print(f"  {name:<28} {ms:>7.2f} ms {calls:>7.1f}")
    print(
        f"\ngoals: found ≥ {GOALS['found']:.0%}, no FP, single ≤ {GOALS['pos_p95'] * 1e3:.0f} mm / "
        f"{GOALS['yaw_p95']:.0f}°, touching ≤ {GOALS['touch_pos'] * 1e3:.0f} mm / "
        f"{GOALS['touch_yaw']:.0f}° at p95"
    )
    for err, name, message in sorted(worst, reverse=True)[: args.worst]:
        print(f"  {err:6.2f} {name}: {message}")
    if args.dump:
        args.dump.write_text(json.dumps(dump, indent=0))
    return 0


if __name__ == "__main__":
    sys.exit(main())

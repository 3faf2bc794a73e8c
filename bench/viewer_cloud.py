"""The viewer's point cloud (``grabber view --cloud``): what one cloud costs, on a real fleet.

Starts the UR10 fleet (``--robot baxter``: Baxter's) at ``--rate max`` and builds ``--n``
clouds in this process as the viewer does (:class:`objectgrabber.viewer.cloud.CloudSource`,
then the meshcat message of :func:`objectgrabber.viewer.shapes.points`), timing each phase:
``depth`` (``camera/info`` and ``camera/depth``, request to reply), ``deproject`` (pixels to
coloured points in world) and ``encode`` (scene object and msgpack). Baseline, interleaved in
the same run: a bare ``camera/depth`` call, what object_finder pays for its image. Figures:
median and p95 [ms], CPU time of this process a cloud (decoding the reply, deprojecting,
encoding), message size, points kept.

    python bench/viewer_cloud.py [--robot ur10] [--n 30] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import msgspec
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from compose.testing import Fleet  # noqa: E402
from objectgrabber.bus.session import open_client  # noqa: E402
from objectgrabber.frame_tree import FrameTree  # noqa: E402
from objectgrabber.sdk import ObjectFinder  # noqa: E402
from objectgrabber.viewer import shapes  # noqa: E402
from objectgrabber.viewer.cloud import MAX_POINTS, CloudSource  # noqa: E402
from objectgrabber.viewer.drawing import CLOUD_POINT_SIZE  # noqa: E402
from robots.spec import load_robot  # noqa: E402

#: What a refresh should cost at most, request to message, on this machine [s]: a person who
#: presses the button wants the picture within a blink or two.
GOAL = 0.5


def stats(values: list[float]) -> dict[str, float]:
    """Median and p95 [ms] of ``values`` [s]."""
    a = 1000.0 * np.asarray(values)
    return {"median": round(float(np.median(a)), 1), "p95": round(float(np.percentile(a, 95)), 1)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--robot", default="ur10", help="fleet file to start (default ur10)")
    parser.add_argument("--n", type=int, default=30, help="clouds to build (default 30)")
    parser.add_argument("--json", help="write the figures there")
    args = parser.parse_args()
    name = f"bench_cloud_{os.getpid()}"
    with Fleet(args.robot, name=name, overrides={"executor.rate": "max"}) as fleet:
        session = open_client([fleet.endpoint])
        try:
            frames = FrameTree(load_robot(args.robot).frames)
            source = CloudSource(session, name, lambda frame: frames.lookup("world", frame))
            camera = ObjectFinder(session, name)
            encoder = msgspec.msgpack.Encoder()
            phases: dict[str, list[float]] = {
                k: [] for k in ("depth", "deproject", "encode", "total", "bare depth")
            }
            cpu: list[float] = []
            sizes: list[int] = []
            kept: list[int] = []
            first: dict[str, float] | None = None
            for index in range(args.n + 1):
                started = time.perf_counter()
                cpu_start = time.process_time()
                cloud = source.fetch()
                encode_start = time.perf_counter()
                message = encoder.encode(
                    {
                        "type": "set_object",
                        "path": "/objectgrabber/camera/cloud",
                        "object": shapes.points(cloud.points, cloud.colours, CLOUD_POINT_SIZE),
                    }
                )
                done = time.perf_counter()
                cpu_done = time.process_time()
                bare_start = time.perf_counter()
                camera.depth_image()
                bare = time.perf_counter() - bare_start
                row = {
                    **cloud.seconds,
                    "encode": done - encode_start,
                    "total": done - started,
                    "bare depth": bare,
                }
                if index == 0:  # the first builds the per-pixel rays: shown apart
                    first = {k: round(1000 * v, 1) for k, v in row.items()}
                    continue
                for key, value in row.items():
                    phases[key].append(value)
                cpu.append(cpu_done - cpu_start)
                sizes.append(len(message))
                kept.append(len(cloud.points))
        finally:
            session.close()
    load = os.getloadavg()
    summary = {k: stats(v) for k, v in phases.items()}
    figures = {
        "robot": args.robot,
        "clouds": args.n,
        "phases_ms": summary,
        "first_ms": first,
        "cpu_ms": stats(cpu),
        "bytes": int(np.median(sizes)),
        "points": int(np.median(kept)),
        "max_points": MAX_POINTS,
        "ratio_total_to_bare_depth": round(
            float(np.median(phases["total"]) / np.median(phases["bare depth"])), 2
        ),
        "goal_total_s": GOAL,
        "load_average": [round(x, 2) for x in load],
    }
    total = summary["total"]
    print(f"viewer point cloud, {args.robot}, {args.n} clouds (load {load[0]:.2f} {load[1]:.2f})")
    print(f"{'phase':<12} {'median ms':>10} {'p95 ms':>8}")
    for phase, figure in summary.items():
        print(f"{phase:<12} {figure['median']:>10} {figure['p95']:>8}")
    print(f"first cloud [ms]: {first}")
    print(f"CPU of this process a cloud (decode, deproject, encode) [ms]: {figures['cpu_ms']}")
    print(
        f"{figures['points']} points of at most {MAX_POINTS}, message {figures['bytes']} bytes; "
        f"total / bare depth request {figures['ratio_total_to_bare_depth']}"
    )
    verdict = "met" if total["p95"] <= 1000 * GOAL else "missed"
    print(f"goal: a refresh <= {1000 * GOAL:.0f} ms at p95: {total['p95']} ms, {verdict}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

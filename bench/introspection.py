"""What the CLI's features cost the services: a publication with its JSON mirror idle and
watched, against a bare Zenoh put; a moving-frame lookup (forward kinematics from the latest
joint state) against a static one. In one process, through a real router.

    python bench/introspection.py [--n 5000] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from objectgrabber.bus import codec  # noqa: E402
from objectgrabber.bus.node import Publisher  # noqa: E402
from objectgrabber.bus.session import open_client, open_router  # noqa: E402
from objectgrabber.frame_tree import FrameTree  # noqa: E402
from objectgrabber.transforms import Matrix  # noqa: E402
from robots.kinematics import LinkPoses, kinematic_urdf  # noqa: E402
from robots.spec import load_robot  # noqa: E402
from schemas.trajectory import JointState  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def timed(fn: Callable[[], object], n: int) -> list[float]:
    """``n`` wall-clock durations of ``fn()`` [s]."""
    out = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def row(figure: str, samples: list[float], baseline: list[float], name: str) -> dict[str, Any]:
    median = float(np.median(samples)) * 1e6
    base = float(np.median(baseline)) * 1e6
    return {
        "figure": figure,
        "median_us": median,
        "p99_us": float(np.percentile(samples, 99)) * 1e6,
        "ratio": median / base if base else float("nan"),
        "baseline": name,
    }


def bench_publish(endpoint: str, n: int) -> list[dict[str, Any]]:
    """joint_states-sized puts: bare Zenoh, the project's Publisher with its mirror idle, and
    with a subscriber on the mirror (JSON encoding and a second put)."""
    names = [f"joint_{i}" for i in range(6)]
    message = JointState(1.25, names, [0.1 * i for i in range(6)], [0.0] * 6)
    pub_session = open_client([endpoint])
    sub_session = open_client([endpoint])
    try:
        bare = pub_session.declare_publisher("bench/bare", encoding=codec.MSGPACK)
        baseline = timed(lambda: bare.put(codec.encode(message, codec.WireFormat.MSGPACK)), n)
        ours = Publisher(pub_session, "bench/js", JointState, mirror_key="bench/json/js")
        idle = timed(lambda: ours.put(message), n)
        sub = sub_session.declare_subscriber("bench/json/js", lambda _s: None)
        deadline = time.monotonic() + 5.0
        while not ours.mirror_watched and time.monotonic() < deadline:
            time.sleep(0.01)
        watched = timed(lambda: ours.put(message), n)
        sub.undeclare()
        ours.close()
        bare.undeclare()
    finally:
        sub_session.close()
        pub_session.close()
    name = "bare Zenoh put (msgpack encode + put)"
    return [
        row("publish, JSON mirror idle", idle, baseline, name),
        row("publish, JSON mirror watched", watched, baseline, name),
    ]


def bench_frames(n: int) -> list[dict[str, Any]]:
    """Frame lookups in the frames service's tree: a moving pair after each new joint state
    (forward kinematics) against a static pair."""
    spec = load_robot("ur10")
    links = LinkPoses(kinematic_urdf(spec))
    tree = FrameTree(spec.frames, links=links)
    q = list(spec.arm.waiting_pose)
    links.update(0.0, spec.arm.joints, q)
    static = timed(lambda: tree.lookup("world", "system_ref_frame"), n)

    def moving() -> Matrix:
        links.update(0.0, spec.arm.joints, q)
        return tree.lookup("world", "generic_gripper_frame")

    return [row("lookup world -> generic_gripper_frame", timed(moving, n), static, "static pair")]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n", type=int, default=5000, help="repetitions per figure")
    parser.add_argument("--json", help="write the figures here")
    args = parser.parse_args()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_router([endpoint], [])
    try:
        rows = bench_publish(endpoint, args.n) + bench_frames(args.n)
    finally:
        router.close()
    print(f"{'figure':<40} {'median':>10} {'p99':>10} {'ratio':>7}  baseline")
    for r in rows:
        print(
            f"{r['figure']:<40} {r['median_us']:>8.1f}us {r['p99_us']:>8.1f}us "
            f"{r['ratio']:>7.2f}  {r['baseline']}"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

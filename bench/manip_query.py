"""manip_query latency: the running service against a bare Zenoh queryable, JSON and msgpack.

python bench/manip_query.py [--n 2000]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import msgspec

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from bus import free_port, print_table, stats, time_calls  # noqa: E402

from objectgrabber.bus.session import open_client  # noqa: E402

REQUEST = {"object_id": 1000, "gripper_id": 1, "query_code": 10, "grasp_option": 0}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n", type=int, default=2000)
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "objectgrabber.cli.main", "router", "--listen", endpoint],
            stdout=subprocess.DEVNULL,
            cwd=ROOT,
        )
    ]
    try:
        time.sleep(0.5)
        procs.append(
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "services.manip_query",
                    "--fleet",
                    "bench",
                    "--fleet-file",
                    "compose/ur10.toml",
                    "--connect",
                    endpoint,
                ],
                cwd=ROOT,
                stderr=subprocess.DEVNULL,
            )
        )
        session = open_client([endpoint])
        deadline = time.monotonic() + 20
        while not list(session.liveliness().get("grabber/bench/manip_query", timeout=1)):
            if time.monotonic() > deadline:
                raise RuntimeError("manip_query did not start")
            time.sleep(0.1)
        replies = {}
        for enc, codec in (
            ("application/json", msgspec.json),
            ("application/msgpack", msgspec.msgpack),
        ):
            [r] = list(
                session.get(
                    "grabber/bench/manip_query",
                    payload=codec.encode(REQUEST),
                    encoding=enc,
                    timeout=5,
                )
            )
            assert r.ok is not None, r.err
            replies[enc] = r.ok.payload.to_bytes()

        # The baseline: a bare queryable in another process would need its own script; one in a
        # separate session of this process answers on its own thread, as the service does.
        bare_session = open_client([endpoint])

        def bare(query: Any) -> None:
            enc = str(query.encoding)
            query.reply(query.key_expr, replies.get(enc, replies["application/json"]), encoding=enc)

        q = bare_session.declare_queryable("bench/bare_manip", bare)
        time.sleep(0.3)
        rows = []
        for fmt, enc, codec in (
            ("json", "application/json", msgspec.json),
            ("msgpack", "application/msgpack", msgspec.msgpack),
        ):
            payload = codec.encode(REQUEST)
            time_calls(session, "bench/bare_manip", payload, enc, 200)
            time_calls(session, "grabber/bench/manip_query", payload, enc, 200)
            b: list[float] = []
            s: list[float] = []
            for _ in range(10):
                b += time_calls(session, "bench/bare_manip", payload, enc, args.n // 10)
                s += time_calls(session, "grabber/bench/manip_query", payload, enc, args.n // 10)
            bs, ss = stats(b), stats(s)
            rows.append(
                {
                    "figure": f"manip_query GET_GRASP_POSE ({fmt})",
                    **ss,
                    "baseline": f"bare queryable {bs['median_ms']:.3f} ms",
                    "ratio": ss["median_ms"] / bs["median_ms"],
                    "goal": "<= 1.2",
                }
            )
        q.undeclare()
        bare_session.close()
        session.close()
        print_table(rows)
        if args.json:
            Path(args.json).write_text(json.dumps(rows, indent=2))
    finally:
        for p in reversed(procs):
            p.terminate()
            p.wait(10)
    return 0


if __name__ == "__main__":
    sys.exit(main())

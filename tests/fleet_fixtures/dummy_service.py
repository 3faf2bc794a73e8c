"""A configurable stand-in service: ``python -m fleet_fixtures.dummy_service --name N ...``.

It prints its arguments, declares ``grabber/<fleet>/<name>`` after ``--ready-after`` seconds
(never with ``--never-ready``), exits with ``--exit-code`` after ``--crash-after`` seconds if
given, and otherwise runs until SIGINT / SIGTERM. Unknown options are accepted and printed.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading

from objectgrabber.bus.session import open_client


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--fleet", required=True)
    parser.add_argument("--fleet-file")
    parser.add_argument("--connect", action="append")
    parser.add_argument("--world")  # the supervisor passes the fleet's world to every service
    parser.add_argument("--name", required=True)
    parser.add_argument("--ready-after", type=float, default=0.0)
    parser.add_argument("--never-ready", action="store_true")
    parser.add_argument("--crash-after", type=float, default=-1.0)
    parser.add_argument("--exit-code", type=int, default=1)
    args, extra = parser.parse_known_args()
    print(f"{args.name} args: {' '.join(sys.argv[1:])}", flush=True)
    print(f"{args.name} extra: {' '.join(extra)}", flush=True)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    session = open_client(args.connect)
    token = None
    try:
        for i in range(3):
            print(f"{args.name} warming up {i}", flush=True)
        if not args.never_ready and not stop.wait(args.ready_after):
            token = session.liveliness().declare_token(f"grabber/{args.fleet}/{args.name}")
            print(f"{args.name} ready", flush=True)
        if args.crash_after >= 0 and not stop.wait(args.crash_after):
            print(f"{args.name} crashing with exit code {args.exit_code}", flush=True)
            os._exit(args.exit_code)
        stop.wait()
    finally:
        if token is not None:
            token.undeclare()
        session.close()
    print(f"{args.name} stopped", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

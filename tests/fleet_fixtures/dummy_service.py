"""A configurable stand-in service: ``python -m fleet_fixtures.dummy_service --name N ...``.

It prints its arguments, waits for the services its fleet file's ``depends`` names (as every
real service does, :func:`services.runtime.run_node`), declares ``grabber/<fleet>/<name>``
after ``--ready-after`` more seconds
(never with ``--never-ready``), exits with ``--exit-code`` after ``--crash-after`` seconds if
given, and otherwise runs until SIGINT / SIGTERM. Unknown options are accepted and printed.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading

from compose.fleet import load_fleet
from objectgrabber.bus.node import Node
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
    session = open_client(args.connect)
    own = load_fleet(args.fleet_file).services.get(args.name) if args.fleet_file else None
    node = Node(args.name, args.fleet, session, own.depends if own is not None else ())
    stop = threading.Event()

    def on_signal(*_: object) -> None:
        stop.set()
        node.shutdown()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    token = None
    try:
        for i in range(3):
            print(f"{args.name} warming up {i}", flush=True)
        node.wait_for_dependencies(timeout=30.0)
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

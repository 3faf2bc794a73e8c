"""``grabber demo FLEET``: the pick-and-place demo with a summary."""

from __future__ import annotations

import argparse
from typing import Any

from objectgrabber.cli.common import EXIT_ERROR_REPLY, emit


def cmd_demo(args: argparse.Namespace) -> int:
    """Start the fleet, run the example client, print the summary, stop the fleet."""
    from compose.errors import SupervisorError
    from objectgrabber.demo import DemoError, run_demo

    endpoint = args.connect[0] if args.connect else None
    try:
        report = run_demo(args.fleet, args.rate, endpoint, echo=not args.json)
    except (DemoError, SupervisorError) as exc:
        print(f"grabber demo: {exc}")
        return EXIT_ERROR_REPLY
    if args.json:
        emit(args, {**report.__dict__, "ok": report.ok})
    else:
        print("\n".join(report.lines()))
    return 0 if report.ok else EXIT_ERROR_REPLY


def add_parsers(sub: Any, common: argparse.ArgumentParser) -> None:
    """Register ``demo``."""
    p = sub.add_parser("demo", parents=[common], help="run the pick-and-place demo on a fleet")
    p.add_argument("fleet", nargs="?", default="ur10", help="ur10 (default) or baxter")
    p.add_argument(
        "--rate", default="realtime", help="simulation speed: realtime (default), max, or a factor"
    )
    p.set_defaults(func=cmd_demo)

"""``grabber demo FLEET``: the pick-and-place demo with a summary."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from objectgrabber.cli.common import EXIT_ERROR_REPLY, emit


def cmd_demo(args: argparse.Namespace) -> int:
    """Start the fleet, run the example client, print the summary, stop the fleet."""
    from compose.errors import SupervisorError
    from objectgrabber.demo import DemoError, run_demo

    endpoint = args.connect[0] if args.connect else None
    try:
        record = Path(args.record) if args.record else None
        report = run_demo(args.fleet, args.rate, endpoint, echo=not args.json, record=record)
    except (DemoError, SupervisorError) as exc:
        print(f"grabber demo: {exc}")
        return EXIT_ERROR_REPLY
    if args.json:
        fields = {k: v for k, v in report.__dict__.items() if k != "recording"}
        if report.recording is not None:
            fields["pictures"] = [str(p) for p in report.recording.snapshots]
            fields["plot"] = str(report.recording.plot) if report.recording.plot else None
        emit(args, {**fields, "ok": report.ok})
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
    p.add_argument(
        "--record",
        metavar="DIR",
        help="save snapshots of the key stages and a joint plot (PNG) in DIR",
    )
    p.set_defaults(func=cmd_demo)

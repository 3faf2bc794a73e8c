"""``grabber``: the command line of the object grabber (modelled on ``ros2`` and Zenoh's tools).

Exit codes: 0 ok, 1 error reply, 2 usage, 3 no such service or no router.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from objectgrabber.cli.common import EXIT_USAGE, run_guarded

#: CLI modules that register commands (each has ``add_parsers(sub, common)``).
COMMAND_MODULES = (
    "objectgrabber.cli.bus_commands",
    "objectgrabber.cli.action_commands",
    "objectgrabber.cli.fleet_commands",
    "objectgrabber.cli.sim_commands",
    "objectgrabber.cli.layer_commands",
    "objectgrabber.cli.task_commands",
    "objectgrabber.cli.find_commands",
    "objectgrabber.cli.demo_commands",
    "objectgrabber.cli.view_commands",
)


def _add_common(parser: argparse.ArgumentParser, default: object) -> None:
    parser.add_argument(
        "--connect",
        action="append",
        default=default,
        help="router endpoint (repeatable; default $GRABBER_ZENOH_CONNECT or tcp/127.0.0.1:7447)",
    )
    parser.add_argument(
        "--json", action="store_true", default=default, help="machine-readable JSON output"
    )
    parser.add_argument(
        "--timeout", type=float, default=default, help="reply timeout [s] (default 10)"
    )


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser."""
    parser = argparse.ArgumentParser(
        prog="grabber",
        description="Object grabber: start fleets, call services, send goals.",
        epilog="Exit codes: 0 ok, 1 error reply, 2 usage, 3 no such service or no router.",
    )
    _add_common(parser, None)
    parser.set_defaults(connect=None, json=False, timeout=10.0)
    # Subcommands accept the same options after their name; SUPPRESS keeps the top-level value.
    common = argparse.ArgumentParser(add_help=False)
    _add_common(common, argparse.SUPPRESS)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        module.add_parsers(sub, common)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``grabber`` console script."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else EXIT_USAGE
    return run_guarded(args, args.func)


if __name__ == "__main__":
    sys.exit(main())

"""``grabber``: the command line of the object grabber (modelled on ``ros2`` and Zenoh's tools).

Exit codes: 0 ok, 1 error reply, 2 usage, 3 no such service or no router.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import signal
import sys
from collections.abc import Sequence
from typing import Any

from objectgrabber.cli.common import EXIT_USAGE, run_guarded

#: CLI modules that register commands (each has ``add_parsers(sub, common)``).
COMMAND_MODULES = (
    "objectgrabber.cli.bus_commands",
    "objectgrabber.cli.node_commands",
    "objectgrabber.cli.topic_commands",
    "objectgrabber.cli.param_commands",
    "objectgrabber.cli.action_commands",
    "objectgrabber.cli.frame_commands",
    "objectgrabber.cli.fleet_commands",
    "objectgrabber.cli.sim_commands",
    "objectgrabber.cli.layer_commands",
    "objectgrabber.cli.task_commands",
    "objectgrabber.cli.find_commands",
    "objectgrabber.cli.demo_commands",
    "objectgrabber.cli.view_commands",
)


#: Commands that run until stopped and own child processes or servers: a closed stdout must
#: not kill them (the others die quietly on a broken pipe, as ``ros2 … | head`` does).
LONG_RUNNING = ("up", "router", "view", "demo")


class CommandParser(argparse.ArgumentParser):
    """An argument parser whose usage errors name the command they are about: a leaf
    command refuses extra words itself, with its own usage, instead of leaving them to the
    top-level parser (which would print the top-level usage)."""

    def parse_known_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> tuple[argparse.Namespace, list[str]]:
        parsed, extras = super().parse_known_args(args, namespace)
        if extras and self._subparsers is None:
            words = getattr(parsed, "words", None)
            if isinstance(words, list) and not any(e.startswith("-") for e in extras):
                words += extras  # `call ur10 frames --json '{…}'`: options between the words
                return parsed, []
            self.error(f"unexpected arguments: {' '.join(extras)}")
        return parsed, extras


def version() -> str:
    """The installed distribution's version."""
    try:
        return importlib.metadata.version("objectgrabber")
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed)"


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
    parser = CommandParser(
        prog="grabber",
        description="Object grabber: start fleets, call services, send goals.",
        epilog="Exit codes: 0 ok, 1 error reply, 2 usage, 3 no such service or no router.",
    )
    _add_common(parser, None)
    parser.add_argument("--version", action="version", version=f"grabber {version()}")
    parser.set_defaults(connect=None, json=False, timeout=10.0)
    # Subcommands accept the same options after their name; SUPPRESS keeps the top-level value.
    common = CommandParser(add_help=False)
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
    if args.command not in LONG_RUNNING:
        _die_on_broken_pipe()
    return run_guarded(args, args.func)


def _die_on_broken_pipe(*_: Any) -> None:
    """A closed stdout (``grabber … | head -3``) ends the process quietly, like any Unix tool,
    instead of a BrokenPipeError traceback from whichever thread printed."""
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)


if __name__ == "__main__":
    sys.exit(main())

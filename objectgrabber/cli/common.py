"""What every CLI command shares: exit codes, the session, printing replies."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import msgspec
import zenoh

from objectgrabber.bus.errors import BusError, NoRouterError, NoServiceError, ServiceError
from objectgrabber.bus.session import default_endpoints, open_client
from objectgrabber.cli.output import dumps, readable
from schemas import keys

EXIT_OK = 0
EXIT_ERROR_REPLY = 1
EXIT_USAGE = 2
EXIT_NO_SERVICE = 3


class CliExit(Exception):
    """Stop the command with an exit code and a message for stderr."""

    def __init__(self, code: int, message: str = "") -> None:
        self.code = code
        self.message = message
        super().__init__(message)


def endpoints(args: argparse.Namespace) -> list[str]:
    """The router endpoints from ``--connect`` or the environment."""
    return list(getattr(args, "connect", None) or default_endpoints())


@contextmanager
def session(args: argparse.Namespace) -> Iterator[zenoh.Session]:
    """A client session, closed on exit; no router → exit 3 naming the endpoint tried."""
    try:
        s = open_client(endpoints(args))
    except NoRouterError as exc:
        raise CliExit(EXIT_NO_SERVICE, str(exc)) from exc
    try:
        yield s
    finally:
        s.close()


def to_plain(value: Any) -> Any:
    """A msgspec value as plain JSON-compatible builtins."""
    return msgspec.to_builtins(value)


def emit(args: argparse.Namespace, value: Any, key: str | None = None) -> None:
    """Print a value answered on ``key``: one JSON line of the wire values with ``--json``;
    otherwise indented, floats rounded and each code's name beside it."""
    plain = to_plain(value)
    if getattr(args, "json", False):
        print(dumps(plain, compact=True), flush=True)
    else:
        print(dumps(readable(plain, key), compact=False), flush=True)


#: How the CLI names a key; every usage error about one repeats it.
KEY_RULE = "a whole key (grabber/FLEET/NAME), FLEET NAME, or NAME --fleet FLEET"


def _looks_like_json(word: str) -> bool:
    """A JSON value (a payload or a parameter's value), not a fleet's or a key's name."""
    return (
        word[:1] in ("{", "[", '"', "-", ".")
        or word[:1].isdigit()
        or word
        in (
            "true",
            "false",
            "null",
        )
    )


def split_target(
    words: list[str], fleet: str | None, what: str, prefix: str = ""
) -> tuple[str, list[str]]:
    """The whole key named by the first words of a command line and the words left after it.

    ``words`` start with a whole key (``grabber/ur10/frames``), with ``FLEET NAME``
    (``ur10 frames``), or with ``NAME`` when ``fleet`` (``--fleet``) is given. ``prefix`` is
    put before a relative NAME (``params`` for a parameter). A usage error (exit 2) says what
    was wrong and how to write it.
    """
    if not words:
        raise CliExit(EXIT_USAGE, f"name the {what}: {KEY_RULE}")
    first = words[0]
    relative = f"{prefix}/" if prefix else ""
    if first.startswith(keys.ROOT + "/"):
        return first, words[1:]
    try:
        if fleet is not None:
            return keys.service_key(keys.check_name(fleet), relative + first.strip("/")), words[1:]
        if len(words) >= 2 and not _looks_like_json(words[1]):
            return keys.service_key(keys.check_name(first), relative + words[1].strip("/")), words[
                2:
            ]
    except ValueError as exc:
        raise CliExit(EXIT_USAGE, f"{exc}; name the {what} with {KEY_RULE}") from exc
    raise CliExit(
        EXIT_USAGE,
        f"{what} {first!r} is not a whole key and no fleet is given: write "
        f"grabber/FLEET/{relative}{first}, FLEET {first}, or {first} --fleet FLEET",
    )


def no_more(words: list[str], what: str) -> None:
    """A usage error (exit 2) naming the words a command did not expect."""
    if words:
        raise CliExit(EXIT_USAGE, f"unexpected {' '.join(map(repr, words))} after the {what}")


def fleet_of(args: argparse.Namespace) -> str:
    """The fleet from a positional FLEET or ``--fleet`` (one of them; a usage error if neither
    or two different ones)."""
    positional = getattr(args, "fleet", None)
    option = getattr(args, "fleet_option", None)
    if positional and option and positional != option:
        raise CliExit(EXIT_USAGE, f"two fleets given: {positional!r} and --fleet {option!r}")
    name = positional or option
    if not name:
        raise CliExit(EXIT_USAGE, "name the fleet: FLEET or --fleet FLEET")
    try:
        return keys.check_name(name)
    except ValueError as exc:
        raise CliExit(EXIT_USAGE, str(exc)) from exc


def add_fleet_argument(parser: argparse.ArgumentParser, optional: bool = False) -> None:
    """A positional FLEET that ``--fleet FLEET`` may replace (read it with :func:`fleet_of`)."""
    help_text = "fleet name, e.g. ur10 (or --fleet FLEET)"
    parser.add_argument(
        "fleet", nargs="?", help=help_text + (" (default: every fleet)" if optional else "")
    )
    parser.add_argument("--fleet", dest="fleet_option", metavar="FLEET", help="the fleet")


def parse_json_arg(text: str | None, what: str = "payload") -> Any:
    """Parse a JSON argument; a usage error (exit 2) if it is not JSON."""
    if text is None:
        return None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise CliExit(EXIT_USAGE, f"{what} is not valid JSON: {exc}") from exc


def run_guarded(args: argparse.Namespace, func: Any) -> int:
    """Run a command, turning bus errors into exit codes and messages."""
    try:
        result = func(args)
        return int(result or 0)
    except CliExit as exc:
        if exc.message:
            print(f"grabber: {exc.message}", file=sys.stderr)
        return exc.code
    except ServiceError as exc:
        if getattr(args, "json", False):
            print(json.dumps({"code": exc.code, "message": exc.message}), flush=True)
        print(f"error: {exc.code}: {exc.message}", file=sys.stderr)
        return EXIT_ERROR_REPLY
    except NoServiceError as exc:
        print(f"grabber: {exc}", file=sys.stderr)
        return EXIT_NO_SERVICE
    except NoRouterError as exc:
        print(f"grabber: {exc}", file=sys.stderr)
        return EXIT_NO_SERVICE
    except BusError as exc:
        print(f"grabber: {exc}", file=sys.stderr)
        return EXIT_ERROR_REPLY
    except KeyboardInterrupt:
        return 130

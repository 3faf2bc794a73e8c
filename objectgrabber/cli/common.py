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


def emit(args: argparse.Namespace, value: Any) -> None:
    """Print a value: one JSON line with ``--json``, indented JSON otherwise."""
    plain = to_plain(value)
    if getattr(args, "json", False):
        print(json.dumps(plain, separators=(",", ":")), flush=True)
    else:
        print(json.dumps(plain, indent=2), flush=True)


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

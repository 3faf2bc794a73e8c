"""CLI commands on the bus: router, list, service call, topic echo, param, interface."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from typing import Any

from objectgrabber.bus import codec
from objectgrabber.bus.service import ServiceClient
from objectgrabber.bus.session import default_endpoints, open_router
from objectgrabber.cli.common import (
    EXIT_NO_SERVICE,
    EXIT_USAGE,
    CliExit,
    emit,
    parse_json_arg,
    session,
)
from objectgrabber.fleet_status import live_services
from schemas import keys, registry


def cmd_router(args: argparse.Namespace) -> int:
    """Run a Zenoh router in the foreground until Ctrl-C."""
    listen = args.listen or default_endpoints()
    router = open_router(listen, args.peer or [])
    print(f"router {router.zid()} listening on {', '.join(listen)}", flush=True)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        router.close()
    return 0


def cmd_list(args: argparse.Namespace) -> int:
    """List the live services (liveliness tokens) of one fleet or of all."""
    with session(args) as s:
        fleets = live_services(s, args.fleet, timeout=args.timeout)
    if args.json:
        emit(args, fleets)
        return 0
    if not fleets:
        where = f"fleet {args.fleet!r}" if args.fleet else "any fleet"
        print(f"no services of {where} are running")
        return EXIT_NO_SERVICE if args.fleet else 0
    for fleet, services in fleets.items():
        print(f"fleet {fleet}")
        for name, state in services.items():
            print(f"  {name:<18} {state}")
    return 0


def cmd_service_call(args: argparse.Namespace) -> int:
    """Call a service with a JSON payload and print its reply."""
    key = keys.resolve(args.key, args.fleet)
    payload = parse_json_arg(args.payload)
    with session(args) as s:
        client: ServiceClient[Any] = ServiceClient(
            s, key, timeout=args.timeout, fmt=codec.WireFormat.JSON
        )
        reply = client.call(payload if args.payload is not None else None)
    emit(args, reply)
    return 0


def cmd_topic_echo(args: argparse.Namespace) -> int:
    """Print publications on a key as JSON until ``--count`` messages or ``--timeout``."""
    key = keys.resolve(args.key, args.fleet)
    received = 0
    done = threading.Event()
    lock = threading.Lock()

    def on_sample(sample: Any) -> None:
        nonlocal received
        try:
            fmt = codec.format_of(sample.encoding)
            value = codec.decode(sample.payload.to_bytes(), Any, fmt)
        except Exception:
            value = {"raw": sample.payload.to_bytes().decode("utf-8", "replace")}
        with lock:
            if done.is_set():
                return
            received += 1
            if args.json:
                print(json.dumps(value, separators=(",", ":")), flush=True)
            else:
                print(f"--- {sample.key_expr}\n{json.dumps(value, indent=2)}", flush=True)
            if args.count and received >= args.count:
                done.set()

    with session(args) as s:
        sub = s.declare_subscriber(key, on_sample)
        try:
            deadline = time.monotonic() + args.duration if args.duration else None
            while not done.wait(0.1):
                if deadline is not None and time.monotonic() > deadline:
                    break
        except KeyboardInterrupt:
            pass
        finally:
            done.set()
            sub.undeclare()
    if args.count and received < args.count:
        print(f"grabber: got {received} of {args.count} messages on {key}", file=sys.stderr)
        return EXIT_NO_SERVICE if received == 0 else 1
    return 0


def _param_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def cmd_param(args: argparse.Namespace) -> int:
    """Read or write a parameter of a fleet."""
    with session(args) as s:
        if args.param_command == "get":
            client: ServiceClient[Any] = ServiceClient(
                s,
                keys.param_key(args.fleet, args.name),
                timeout=args.timeout,
                fmt=codec.WireFormat.JSON,
            )
            reply = client.call(None)
        else:
            client = ServiceClient(
                s,
                keys.param_set_key(args.fleet, args.name),
                timeout=args.timeout,
                fmt=codec.WireFormat.JSON,
            )
            reply = client.call({"value": _param_value(args.value)})
    if args.json:
        emit(args, reply)
    else:
        print(json.dumps(reply["value"]))
    return 0


def cmd_interface(args: argparse.Namespace) -> int:
    """Show a message's JSON schema, or list the messages."""
    if args.interface_command == "list":
        for name in registry.messages():
            print(name)
        return 0
    try:
        schema = registry.schema(args.name)
    except KeyError as exc:
        raise CliExit(EXIT_USAGE, str(exc.args[0])) from exc
    print(json.dumps(schema, indent=None if args.json else 2))
    return 0


def add_parsers(sub: Any, common: argparse.ArgumentParser) -> None:
    """Register the bus commands on the CLI's subparsers."""
    p = sub.add_parser("router", parents=[common], help="run a Zenoh router in the foreground")
    p.add_argument("--listen", action="append", help="endpoint to listen on (repeatable)")
    p.add_argument("--peer", action="append", help="another router to link to (repeatable)")
    p.set_defaults(func=cmd_router)

    p = sub.add_parser("list", parents=[common], help="list running services")
    p.add_argument("fleet", nargs="?", help="only this fleet")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("service", help="call a service")
    ssub = p.add_subparsers(dest="service_command", required=True)
    c = ssub.add_parser("call", parents=[common], help="call KEY with a JSON payload")
    c.add_argument("key", help="key expression, absolute or relative to --fleet")
    c.add_argument("payload", nargs="?", help="request as JSON (omit for no payload)")
    c.add_argument("--fleet", help="fleet for a relative KEY")
    c.set_defaults(func=cmd_service_call)

    p = sub.add_parser("topic", help="watch publications")
    tsub = p.add_subparsers(dest="topic_command", required=True)
    e = tsub.add_parser("echo", parents=[common], help="print messages published on KEY")
    e.add_argument("key", help="key expression, absolute or relative to --fleet")
    e.add_argument("--fleet", help="fleet for a relative KEY")
    e.add_argument("--count", type=int, default=0, help="stop after N messages")
    e.add_argument(
        "--duration", type=float, default=0.0, help="stop after S seconds (default: Ctrl-C)"
    )
    e.set_defaults(func=cmd_topic_echo)

    p = sub.add_parser("param", help="read or write parameters")
    psub = p.add_subparsers(dest="param_command", required=True)
    g = psub.add_parser("get", parents=[common], help="read FLEET's parameter NAME")
    g.add_argument("fleet")
    g.add_argument("name")
    g.set_defaults(func=cmd_param)
    s = psub.add_parser("set", parents=[common], help="write FLEET's parameter NAME")
    s.add_argument("fleet")
    s.add_argument("name")
    s.add_argument("value", help="new value (JSON; a bare word is a string)")
    s.set_defaults(func=cmd_param)

    p = sub.add_parser("interface", help="show message definitions")
    isub = p.add_subparsers(dest="interface_command", required=True)
    sh = isub.add_parser("show", parents=[common], help="print a message's JSON schema")
    sh.add_argument("name", help="message name, e.g. ManipQueryRequest")
    sh.set_defaults(func=cmd_interface)
    ls = isub.add_parser("list", parents=[common], help="list message names")
    ls.set_defaults(func=cmd_interface)

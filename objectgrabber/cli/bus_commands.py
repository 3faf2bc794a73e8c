"""CLI commands on the bus: router, list, service call|list, interface list|show."""

from __future__ import annotations

import argparse
import re
import signal
import threading
from typing import Any

import msgspec

from objectgrabber import discovery
from objectgrabber.bus import codec
from objectgrabber.bus.service import ServiceClient
from objectgrabber.bus.session import default_endpoints, open_router
from objectgrabber.cli.common import (
    EXIT_NO_SERVICE,
    EXIT_USAGE,
    KEY_RULE,
    CliExit,
    add_fleet_argument,
    emit,
    no_more,
    parse_json_arg,
    session,
    split_target,
)
from objectgrabber.cli.node_commands import list_graph
from objectgrabber.cli.output import dumps, interface_of_message
from objectgrabber.fleet_status import live_services
from schemas import registry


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
    fleet = args.fleet or args.fleet_option
    with session(args) as s:
        fleets = live_services(s, fleet, timeout=args.timeout)
    if args.json:
        emit(args, fleets)
        return 0
    if not fleets:
        where = f"fleet {fleet!r}" if fleet else "any fleet"
        print(f"no services of {where} are running")
        return EXIT_NO_SERVICE if fleet else 0
    for name, services in fleets.items():
        print(f"fleet {name}")
        for service, state in services.items():
            print(f"  {service:<18} {state}")
    return 0


def cmd_service_call(args: argparse.Namespace) -> int:
    """Call a service with a JSON payload and print its reply."""
    key, rest = split_target(args.words, args.fleet, "service")
    text = rest[0] if rest else None
    no_more(rest[1:], "payload")
    payload = parse_json_arg(text)
    with session(args) as s:
        client: ServiceClient[Any] = ServiceClient(
            s, key, timeout=args.timeout, fmt=codec.WireFormat.JSON
        )
        reply = client.call(payload if text is not None else None)
    emit(args, reply, key)
    return 0


def cmd_service_list(args: argparse.Namespace) -> int:
    """List the services the running services declare (``ros2 service list``)."""
    return list_graph(args, discovery.services)


#: ``name [unit]`` or ````name```` ``[unit]`` in a docstring: the unit of a field.
_UNIT = re.compile(r"`{0,2}(\w+)`{0,2}\s*\[([^\]]+)\]")
#: Sphinx roles in docstrings, shown as their plain target: :class:`schemas.codes.X` → X.
_ROLE = re.compile(r":\w+:`(?:[\w.]*\.)?(\w+)`")


def plain_doc(message: type) -> str:
    """A message's docstring on one line, without Sphinx markup."""
    return _ROLE.sub(r"\1", " ".join((message.__doc__ or "").split())).replace("``", "")


def field_units(message: type) -> dict[str, str]:
    """Units its docstring gives the fields (``stamp [s, simulated]``, ``positions [rad]``)."""
    fields = set(getattr(message, "__struct_fields__", ()))
    units: dict[str, str] = {}
    for word, unit in _UNIT.findall(message.__doc__ or ""):
        for name in (word, word.removesuffix("s"), word.removesuffix("ies") + "y"):
            if name in fields:
                units.setdefault(name, unit)
    return units


def _field_lines(message: type[msgspec.Struct]) -> list[str]:
    """One line per field: name, type, unit, default and constraints from the JSON schema,
    the codes it carries."""
    schema = msgspec.json.schema(message)
    defs = schema.get("$defs", {})
    ref = schema.get("$ref", "")
    body = defs.get(ref.rsplit("/", 1)[-1], schema) if ref else schema
    required = set(body.get("required", []))
    interface = interface_of_message(message.__name__)
    units = field_units(message)
    lines = []
    for name, prop in body.get("properties", {}).items():
        kind = _type_text(prop)
        limits = [
            f"{word} {prop[k]}"
            for k, word in (
                ("exclusiveMinimum", ">"),
                ("minimum", "≥"),
                ("exclusiveMaximum", "<"),
                ("maximum", "≤"),
            )
            if k in prop
        ]
        default = "" if name in required else f" = {dumps(prop.get('default'), compact=True)}"
        unit = f" [{units[name]}]" if name in units else ""
        line = f"  {name}: {kind}{unit}{default}" + (f"  ({', '.join(limits)})" if limits else "")
        enum = interface.codes.get(name) if interface else None
        if enum is not None:
            line += f"\n      {enum.__name__}: " + ", ".join(f"{m.name} {m.value}" for m in enum)
        lines.append(line)
    return lines


def _type_text(prop: dict[str, Any]) -> str:
    if "$ref" in prop:
        return str(prop["$ref"]).rsplit("/", 1)[-1]
    if "anyOf" in prop:
        return " | ".join(_type_text(p) for p in prop["anyOf"])
    kind = prop.get("type", "any")
    if kind == "array":
        return f"list[{_type_text(prop.get('items', {}))}]"
    return "null" if kind == "null" else str(kind)


def cmd_interface(args: argparse.Namespace) -> int:
    """List the messages, or show one: its fields, units and codes (its schema with --json)."""
    if args.interface_command == "list":
        for name in registry.messages():
            print(name)
        return 0
    try:
        message = registry.lookup(args.name)
    except KeyError as exc:
        raise CliExit(EXIT_USAGE, str(exc.args[0])) from exc
    if args.json:
        print(dumps(registry.schema(args.name), compact=True))
        return 0
    doc = plain_doc(message)
    print(f"{message.__name__}: {doc}" if doc else message.__name__)
    print("\n".join(_field_lines(message)))
    return 0


def add_parsers(sub: Any, common: argparse.ArgumentParser) -> None:
    """Register the bus commands on the CLI's subparsers."""
    p = sub.add_parser("router", parents=[common], help="run a Zenoh router in the foreground")
    p.add_argument("--listen", action="append", help="endpoint to listen on (repeatable)")
    p.add_argument("--peer", action="append", help="another router to link to (repeatable)")
    p.set_defaults(func=cmd_router)

    p = sub.add_parser("list", parents=[common], help="list running services and their state")
    add_fleet_argument(p, optional=True)
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("service", help="call services, list them")
    ssub = p.add_subparsers(dest="service_command", required=True, metavar="VERB")
    c = ssub.add_parser(
        "call",
        parents=[common],
        help="call a service with a JSON payload",
        description=f"Call a service, named by {KEY_RULE}, with an optional JSON payload.",
    )
    c.add_argument("words", nargs="+", metavar="SERVICE [PAYLOAD]", help=f"{KEY_RULE}; JSON")
    c.add_argument("--fleet", help="fleet of a relative NAME")
    c.set_defaults(func=cmd_service_call)
    ls = ssub.add_parser("list", parents=[common], help="list the services being served")
    ls.add_argument("fleet", nargs="?", help="only this fleet")
    ls.add_argument("-t", "--show-types", action="store_true", help="show request types")
    ls.set_defaults(func=cmd_service_list)

    p = sub.add_parser("interface", help="show message definitions")
    isub = p.add_subparsers(dest="interface_command", required=True, metavar="VERB")
    sh = isub.add_parser(
        "show", parents=[common], help="a message's fields, units and codes (--json: its schema)"
    )
    sh.add_argument("name", help="message name, e.g. ManipQueryRequest")
    sh.set_defaults(func=cmd_interface)
    ls = isub.add_parser("list", parents=[common], help="list message names")
    ls.set_defaults(func=cmd_interface)

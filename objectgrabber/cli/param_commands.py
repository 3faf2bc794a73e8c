"""``grabber param get|set|list|dump``: a fleet's parameter store, as ``ros2 param`` shows it."""

from __future__ import annotations

import argparse
import json
from typing import Any

from objectgrabber.bus import codec
from objectgrabber.bus.service import ServiceClient
from objectgrabber.cli.common import (
    EXIT_USAGE,
    CliExit,
    add_fleet_argument,
    emit,
    fleet_of,
    no_more,
    session,
    split_target,
)
from objectgrabber.cli.output import dumps
from schemas import keys


def _param_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _call(args: argparse.Namespace, key: str, request: Any = None) -> Any:
    with session(args) as s:
        client: ServiceClient[Any] = ServiceClient(
            s, key, timeout=args.timeout, fmt=codec.WireFormat.JSON
        )
        return client.call(request)


def cmd_get_set(args: argparse.Namespace) -> int:
    """Read or write one parameter (``grabber param get ur10 gripper_id``)."""
    key, rest = split_target(args.words, args.fleet, "parameter", prefix=keys.PARAMS)
    parts = key.split("/")
    if len(parts) != 4 or parts[2] != keys.PARAMS:
        raise CliExit(EXIT_USAGE, f"{key!r} is not a parameter's key (grabber/FLEET/params/NAME)")
    if args.param_command == "get":
        no_more(rest, "parameter")
        reply = _call(args, key)
    else:
        if not rest:
            raise CliExit(
                EXIT_USAGE, f"give the new value of {parts[3]} (JSON; a bare word is a string)"
            )
        no_more(rest[1:], "value")
        reply = _call(args, f"{key}/{keys.SET}", {"value": _param_value(rest[0])})
    if args.json:
        emit(args, reply)
    else:
        print(dumps(reply["value"], compact=True))
    return 0


def _table(args: argparse.Namespace) -> dict[str, Any]:
    reply = _call(args, keys.params_key(fleet_of(args)))
    return dict(reply["params"])


def cmd_list(args: argparse.Namespace) -> int:
    """The names of every parameter of a fleet."""
    table = _table(args)
    if args.json:
        emit(args, sorted(table))
    else:
        for name in table:
            print(f"  {name}")
    return 0


def _toml_value(value: Any) -> str:
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return json.dumps(value, ensure_ascii=False)


def cmd_dump(args: argparse.Namespace) -> int:
    """Every parameter and its value, as TOML (a fleet file's ``[params]`` table) or JSON."""
    table = _table(args)
    if args.json or args.format == "json":
        print(dumps(table, compact=args.json))
        return 0
    print("[params]")
    for name, value in table.items():
        print(f"{name} = {_toml_value(value)}")
    return 0


def add_parsers(sub: Any, common: argparse.ArgumentParser) -> None:
    """Register ``grabber param``."""
    p = sub.add_parser("param", help="read, write, list and dump a fleet's parameters")
    psub = p.add_subparsers(dest="param_command", required=True, metavar="VERB")
    rule = "FLEET NAME, NAME --fleet FLEET, or grabber/FLEET/params/NAME"
    g = psub.add_parser("get", parents=[common], help="read a parameter")
    g.add_argument("words", nargs="+", metavar="PARAMETER", help=rule)
    g.add_argument("--fleet", help="fleet of a relative NAME")
    g.set_defaults(func=cmd_get_set)
    s = psub.add_parser("set", parents=[common], help="write a parameter")
    s.add_argument(
        "words",
        nargs="+",
        metavar="PARAMETER VALUE",
        help=f"{rule}; the value (JSON; a bare word is a string)",
    )
    s.add_argument("--fleet", help="fleet of a relative NAME")
    s.set_defaults(func=cmd_get_set)
    ls = psub.add_parser("list", parents=[common], help="list a fleet's parameter names")
    add_fleet_argument(ls)
    ls.set_defaults(func=cmd_list)
    d = psub.add_parser("dump", parents=[common], help="every parameter as TOML (or JSON)")
    add_fleet_argument(d)
    d.add_argument("--format", choices=["toml", "json"], default="toml", help="default toml")
    d.set_defaults(func=cmd_dump)

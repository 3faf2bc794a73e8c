"""``grabber node list|info``: the running services, as ``ros2 node`` shows them."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from objectgrabber import discovery
from objectgrabber.cli.common import EXIT_NO_SERVICE, EXIT_USAGE, CliExit, emit, session
from objectgrabber.fleet_status import live_services
from schemas import keys
from schemas.introspection import Endpoint, NodeInfo


def list_graph(
    args: argparse.Namespace,
    table_of: Callable[[list[NodeInfo]], dict[str, discovery.GraphEntry]],
) -> int:
    """Print one kind of the graph's keys (``--show-types``: with their types; ``--json``:
    with their providers and users too); exit 3 when there is none."""
    with session(args) as s:
        table = table_of(discovery.node_infos(s, args.fleet, args.timeout))
    if args.json:
        emit(args, list(table.values()))
        return 0
    for entry in table.values():
        print(f"{entry.key} [{entry.type or '?'}]" if args.show_types else entry.key)
    return 0 if table else EXIT_NO_SERVICE


def cmd_list(args: argparse.Namespace) -> int:
    """Every running service's whole name (``grabber/<fleet>/<service>``), from the
    liveliness tokens."""
    with session(args) as s:
        fleets = live_services(s, args.fleet, timeout=args.timeout)
    names = [
        keys.liveliness_key(fleet, name)
        for fleet, services in fleets.items()
        for name, state in services.items()
        if state == "ready"
    ]
    if args.json:
        emit(args, names)
    else:
        for name in names:
            print(name)
    return 0 if names else EXIT_NO_SERVICE


def _section(title: str, fleet: str, endpoints: list[Endpoint]) -> list[str]:
    lines = [f"  {title}:"]
    for e in endpoints:
        lines.append(f"    {keys.service_key(fleet, e.key)}: {e.type or '?'}")
    return lines


def cmd_info(args: argparse.Namespace) -> int:
    """What one service declares: publishers, subscribers, services, actions."""
    parts = args.node.split("/")
    if len(parts) == 3 and parts[0] == keys.ROOT:
        fleet, name = parts[1], parts[2]
    elif args.name is not None:
        fleet, name = args.node, args.name
    else:
        raise CliExit(
            EXIT_USAGE, f"name the node as {keys.ROOT}/FLEET/NAME or FLEET NAME, not {args.node!r}"
        )
    with session(args) as s:
        infos = [i for i in discovery.node_infos(s, fleet, args.timeout) if i.name == name]
    if not infos:
        raise CliExit(
            EXIT_NO_SERVICE,
            f"no running service {keys.liveliness_key(fleet, name)} (`grabber node list`)",
        )
    info = infos[0]
    if args.json:
        emit(args, info)
        return 0
    print(discovery.node_name(info))
    for title, endpoints in (
        ("Subscribers", info.subscribers),
        ("Publishers", info.publishers),
        ("Service Servers", info.services),
        ("Action Servers", info.actions),
    ):
        print("\n".join(_section(title, fleet, endpoints)))
    return 0


def add_parsers(sub: Any, common: argparse.ArgumentParser) -> None:
    """Register ``grabber node``."""
    p = sub.add_parser("node", help="list running services, show what one declares")
    nsub = p.add_subparsers(dest="node_command", required=True, metavar="VERB")
    ls = nsub.add_parser("list", parents=[common], help="every running service's whole name")
    ls.add_argument("fleet", nargs="?", help="only this fleet")
    ls.set_defaults(func=cmd_list)
    info = nsub.add_parser("info", parents=[common], help="what a service publishes, serves …")
    info.add_argument("node", help=f"{keys.ROOT}/FLEET/NAME, or FLEET")
    info.add_argument("name", nargs="?", help="the service's name when FLEET is given")
    info.set_defaults(func=cmd_info)

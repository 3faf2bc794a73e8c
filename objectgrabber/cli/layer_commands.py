"""CLI shortcuts with names instead of numbers: ``grabber manip …`` and ``grabber gripper …``.

``grabber manip query ur10 --object TOY_BLOCK_ID --gripper STICKY_FINGERS --query
GET_GRASP_POSE_TRANSFORMS`` is the same as the numeric service call.
"""

from __future__ import annotations

import argparse
from enum import IntEnum
from typing import Any

from objectgrabber.cli.common import (
    EXIT_ERROR_REPLY,
    EXIT_USAGE,
    CliExit,
    add_fleet_argument,
    emit,
    fleet_of,
    session,
)
from objectgrabber.sdk.gripper import GripperClient
from objectgrabber.sdk.manip_query import ManipQueryClient
from robots.catalogue import load_gripper_catalogue, load_object_catalogue
from schemas import keys
from schemas.codes import GripperCommand, QueryCode, Strategy
from schemas.manip_query import ManipQueryRequest


def resolve_id(text: str, what: str) -> int:
    """A catalogue ID from a number or a name (``TOY_BLOCK_ID``, ``STICKY_FINGERS``)."""
    if text.lstrip("-").isdigit():
        return int(text)
    catalogue = load_object_catalogue() if what == "object" else load_gripper_catalogue()
    entry = catalogue.by_name(text)
    if entry is None:
        raise CliExit(EXIT_USAGE, f"unknown {what} {text!r}; known: {catalogue.known()}")
    return int(entry.id)


def resolve_code(text: str, enum: type[IntEnum]) -> int:
    """A code from a number or an enum member's name."""
    if text.lstrip("-").isdigit():
        return int(text)
    try:
        return int(enum[text.upper()])
    except KeyError:
        known = ", ".join(f"{m.value} {m.name}" for m in enum)
        raise CliExit(EXIT_USAGE, f"unknown {enum.__name__} {text!r}; known: {known}") from None


def cmd_manip(args: argparse.Namespace) -> int:
    """Ask manip_query with names or numbers."""
    request = ManipQueryRequest(
        resolve_id(args.object, "object"),
        resolve_id(args.gripper, "gripper"),
        resolve_code(args.query, QueryCode),
        resolve_code(args.grasp_option, Strategy),
        resolve_code(args.approach_option, Strategy),
        resolve_code(args.depart_option, Strategy),
    )
    with session(args) as s:
        reply = ManipQueryClient(s, fleet_of(args), timeout=args.timeout).query(request)
    emit(args, reply, keys.MANIP_QUERY)
    return 0


def cmd_gripper(args: argparse.Namespace) -> int:
    """Send a generic gripper command by name."""
    code = GripperCommand[args.command_name.upper().replace("-", "_")]
    with session(args) as s:
        reply = GripperClient(s, fleet_of(args), timeout=args.timeout).command(code)
    emit(args, reply, keys.GRIPPER)
    return 0 if reply.success or code == GripperCommand.TEST_GRASP else EXIT_ERROR_REPLY


def add_parsers(sub: Any, common: argparse.ArgumentParser) -> None:
    """Register ``manip`` and ``gripper``."""
    p = sub.add_parser("manip", help="ask manip_query with names instead of numbers")
    msub = p.add_subparsers(dest="manip_command", required=True)
    q = msub.add_parser("query", parents=[common], help="one manip_query question")
    add_fleet_argument(q)
    q.add_argument(
        "--object", required=True, help="object ID or name, e.g. 1000, TOY_BLOCK_ID or toy_block"
    )
    q.add_argument("--gripper", required=True, help="gripper ID or name, e.g. STICKY_FINGERS")
    q.add_argument("--query", default="GRASP_STRATEGY_OPTIONS_QUERY", help="query code or name")
    q.add_argument("--grasp-option", default="0", help="grasp strategy code or name")
    q.add_argument("--approach-option", default="-1", help="approach strategy (-1: first)")
    q.add_argument("--depart-option", default="-1", help="depart strategy (-1: first)")
    q.set_defaults(func=cmd_manip)

    g = sub.add_parser("gripper", parents=[common], help="generic gripper commands")
    add_fleet_argument(g)
    g.add_argument("command_name", choices=["test-ping", "grasp", "release", "test-grasp"])
    g.set_defaults(func=cmd_gripper)

"""CLI commands for actions: ``grabber action send-goal`` and ``grabber action cancel``."""

from __future__ import annotations

import argparse
import json
import sys
import threading
from typing import Any

from objectgrabber.bus import codec
from objectgrabber.bus.action import ActionClient, new_goal_id
from objectgrabber.cli.common import (
    EXIT_ERROR_REPLY,
    EXIT_NO_SERVICE,
    emit,
    parse_json_arg,
    session,
)
from schemas import keys
from schemas.codes import CancelReturn, GoalStatus


def _line(args: argparse.Namespace, obj: dict[str, Any], human: str) -> None:
    if args.json:
        print(json.dumps(obj, separators=(",", ":")), flush=True)
    else:
        print(human, flush=True)


def cmd_send_goal(args: argparse.Namespace) -> int:
    """Send a goal, print feedback (with --feedback), the final status and the result."""
    key = keys.resolve(args.key, args.fleet)
    goal = parse_json_arg(args.goal, "goal") or {}
    lock = threading.Lock()

    def on_feedback(fb: Any) -> None:
        with lock:
            _line(args, {"feedback": fb}, f"feedback: {json.dumps(fb)}")

    with session(args) as s:
        client: ActionClient[Any, Any] = ActionClient(s, key, fmt=codec.WireFormat.JSON)
        if not client.server_alive():
            print(
                f"grabber: no action server on {key!r}: no such action, or the router's access "
                "control denied it (is the fleet up? `grabber list`)",
                file=sys.stderr,
            )
            return EXIT_NO_SERVICE
        goal_id = new_goal_id()
        with lock:  # feedback that comes before send_goal returns waits for the accepted line
            handle = client.send_goal(goal, on_feedback if args.feedback else None, goal_id)
            _line(args, {"goal_id": goal_id, "accepted": True}, f"goal accepted: {goal_id}")
        try:
            outcome = handle.result(timeout=args.wait)
        except KeyboardInterrupt:
            print("cancelling goal ...", file=sys.stderr, flush=True)
            client.cancel(goal_id)
            outcome = client._wait_result(goal_id, 30.0)
    status = GoalStatus(outcome.status)
    if args.json:
        print(
            json.dumps(
                {
                    "goal_id": goal_id,
                    "status": int(status),
                    "status_name": status.name,
                    "result": outcome.result,
                },
                separators=(",", ":"),
            ),
            flush=True,
        )
    else:
        print(f"status: {status.name}")
        print(f"result: {json.dumps(outcome.result, indent=2)}")
    return 0 if status == GoalStatus.SUCCEEDED else EXIT_ERROR_REPLY


def cmd_cancel(args: argparse.Namespace) -> int:
    """Cancel one goal, or every goal of the server."""
    key = keys.resolve(args.key, args.fleet)
    with session(args) as s:
        reply = ActionClient(s, key, fmt=codec.WireFormat.JSON).cancel(args.goal_id or "")
    emit(args, reply)
    return 0 if reply.return_code == CancelReturn.ERROR_NONE else EXIT_ERROR_REPLY


def add_parsers(sub: Any, common: argparse.ArgumentParser) -> None:
    """Register the action commands."""
    p = sub.add_parser("action", help="send goals to actions, cancel them")
    asub = p.add_subparsers(dest="action_command", required=True)
    g = asub.add_parser("send-goal", parents=[common], help="send a goal and wait for its result")
    g.add_argument("key", help="action key, absolute or relative to --fleet")
    g.add_argument("goal", nargs="?", help="goal as JSON")
    g.add_argument("--fleet", help="fleet for a relative KEY")
    g.add_argument("--feedback", action="store_true", help="print feedback as it arrives")
    g.add_argument("--wait", type=float, default=None, help="longest wait for the result [s]")
    g.set_defaults(func=cmd_send_goal)
    c = asub.add_parser("cancel", parents=[common], help="cancel a goal (all goals if no id)")
    c.add_argument("key", help="action key, absolute or relative to --fleet")
    c.add_argument("goal_id", nargs="?", help="goal UUID (default: every goal)")
    c.add_argument("--fleet", help="fleet for a relative KEY")
    c.set_defaults(func=cmd_cancel)

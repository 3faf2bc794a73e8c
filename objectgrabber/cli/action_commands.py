"""``grabber action send-goal|cancel|list|info``: actions, as ``ros2 action`` shows them."""

from __future__ import annotations

import argparse
import sys
import threading
import time
from typing import Any

from objectgrabber import discovery
from objectgrabber.bus import codec
from objectgrabber.bus.action import ActionClient, new_goal_id
from objectgrabber.cli.common import (
    EXIT_ERROR_REPLY,
    EXIT_NO_SERVICE,
    KEY_RULE,
    CliExit,
    emit,
    no_more,
    parse_json_arg,
    session,
    split_target,
)
from objectgrabber.cli.node_commands import list_graph
from objectgrabber.cli.output import dumps, interfaces, named, readable
from objectgrabber.cli.topic_commands import current_value
from schemas import keys
from schemas.codes import CancelReturn, GoalStatus


class FeedbackLines:
    """Prints a goal's feedback: never before the ``goal accepted:`` line; for people at most
    ``--feedback-rate`` lines per second [Hz] besides each change of stage (0: every
    message), with ``--json`` every message."""

    def __init__(self, args: argparse.Namespace, key: str) -> None:
        self._args = args
        self._key = key
        self._lock = threading.Lock()
        self._held: list[Any] | None = []  # until the goal's acceptance is printed
        self._last_time = -float("inf")
        self._last_stage: Any = None

    def __call__(self, feedback: Any) -> None:
        with self._lock:
            if self._held is not None:
                self._held.append(feedback)
                return
            self._show(feedback)

    def accepted(self, goal_id: str) -> None:
        """Print the acceptance, then whatever feedback came before it."""
        with self._lock:
            _line(self._args, {"goal_id": goal_id, "accepted": True}, f"goal accepted: {goal_id}")
            held, self._held = self._held or [], None
            for feedback in held:
                self._show(feedback)

    def _show(self, feedback: Any) -> None:
        stage = (
            feedback.get("stage", feedback.get("feedback_status"))
            if isinstance(feedback, dict)
            else None
        )
        now = time.monotonic()
        rate = 0.0 if self._args.json else self._args.feedback_rate
        if stage == self._last_stage and rate > 0 and now - self._last_time < 1.0 / rate:
            return
        self._last_time, self._last_stage = now, stage
        _line(
            self._args,
            {"feedback": feedback},
            f"feedback: {dumps(readable(feedback, self._key), compact=True)}",
        )


def _line(args: argparse.Namespace, obj: dict[str, Any], human: str) -> None:
    print(dumps(obj, compact=True) if args.json else human, flush=True)


def cmd_send_goal(args: argparse.Namespace) -> int:
    """Send a goal, print feedback (with --feedback), the final status and the result."""
    key, rest = split_target(args.words, args.fleet, "action")
    text = rest[0] if rest else None
    no_more(rest[1:], "goal")
    goal = parse_json_arg(text, "goal") or {}
    lines = FeedbackLines(args, key)
    with session(args) as s:
        client: ActionClient[Any, Any] = ActionClient(s, key, fmt=codec.WireFormat.JSON)
        if not client.server_alive():
            raise CliExit(
                EXIT_NO_SERVICE,
                f"no action server on {key!r}: no such action, or the router's access "
                "control denied it (is the fleet up? `grabber action list`)",
            )
        goal_id = new_goal_id()
        handle = client.send_goal(goal, lines if args.feedback else None, goal_id)
        lines.accepted(goal_id)
        try:
            outcome = handle.result(timeout=args.wait)
        except KeyboardInterrupt:
            print("cancelling goal ...", file=sys.stderr, flush=True)
            client.cancel(goal_id)
            outcome = client._wait_result(goal_id, 30.0)
    status = GoalStatus(outcome.status)
    if args.json:
        _line(
            args,
            {
                "goal_id": goal_id,
                "status": int(status),
                "status_name": status.name,
                "result": outcome.result,
            },
            "",
        )
    else:
        print(f"status: {status.name}")
        print(f"result: {dumps(readable(outcome.result, key), compact=False)}")
    return 0 if status == GoalStatus.SUCCEEDED else EXIT_ERROR_REPLY


def cmd_cancel(args: argparse.Namespace) -> int:
    """Cancel one goal, or every goal of the server."""
    key, rest = split_target(args.words, args.fleet, "action")
    goal_id = rest[0] if rest else ""
    no_more(rest[1:], "goal id")
    with session(args) as s:
        reply = ActionClient(s, key, fmt=codec.WireFormat.JSON).cancel(goal_id)
    if args.json:
        emit(args, reply)
    else:
        plain = named(
            {"return_code": reply.return_code, "goals_canceling": reply.goals_canceling},
            interfaces()[keys.ACTION].codes,
        )
        print(dumps(plain, compact=False))
    return 0 if reply.return_code == CancelReturn.ERROR_NONE else EXIT_ERROR_REPLY


def cmd_list(args: argparse.Namespace) -> int:
    """Every action the running services serve (``ros2 action list``)."""
    return list_graph(args, discovery.actions)


def cmd_info(args: argparse.Namespace) -> int:
    """An action's server, goal type and state: its goals' status (``ros2 action info``)."""
    key, rest = split_target(args.words, args.fleet, "action")
    no_more(rest, "action")
    with session(args) as s:
        entry = discovery.actions(discovery.node_infos(s, key.split("/")[1], args.timeout)).get(key)
        if entry is None:
            raise CliExit(
                EXIT_NO_SERVICE,
                f"no running service serves the action {key} (`grabber action list`)",
            )
        alive = ActionClient(s, key).server_alive()
        status = current_value(s, keys.action_key(key, keys.STATUS), args.timeout)
    goals = (
        status[0][1].get("status_list", []) if status and isinstance(status[0][1], dict) else None
    )
    info = {
        "key": key,
        "type": entry.type,
        "servers": entry.providers,
        "server_alive": alive,
        "goals": goals,
    }
    if args.json:
        emit(args, info)
        return 0
    print(f"Action: {key}")
    print(f"Goal type: {entry.type or '?'}")
    print(f"Action servers: {len(entry.providers)}")
    for name in entry.providers:
        print(f"    {name} ({'alive' if alive else 'no server token'})")
    if goals is None:
        print("State: unknown (the server answers no status query)")
        return 0
    active = (GoalStatus.ACCEPTED, GoalStatus.EXECUTING, GoalStatus.CANCELING)
    running = [g for g in goals if g.get("status") in active]
    print(f"State: {'busy' if running else 'idle'} ({len(goals)} goals kept)")
    for goal in goals[-10:]:
        status_name = named(goal, interfaces()[keys.ACTION].codes).get("status_name")
        print(f"    {goal.get('goal_id')}  {status_name}")
    return 0


def add_parsers(sub: Any, common: argparse.ArgumentParser) -> None:
    """Register the action commands."""
    p = sub.add_parser("action", help="send goals to actions, cancel them, list and inspect them")
    asub = p.add_subparsers(dest="action_command", required=True, metavar="VERB")
    g = asub.add_parser("send-goal", parents=[common], help="send a goal and wait for its result")
    g.add_argument("words", nargs="+", metavar="ACTION [GOAL]", help=f"{KEY_RULE}; goal as JSON")
    g.add_argument("--fleet", help="fleet of a relative NAME")
    g.add_argument("-f", "--feedback", action="store_true", help="print feedback as it arrives")
    g.add_argument(
        "--feedback-rate",
        type=float,
        default=2.0,
        help="feedback lines per second at most, besides stage changes (default 2; 0: all)",
    )
    g.add_argument("--wait", type=float, default=None, help="longest wait for the result [s]")
    g.set_defaults(func=cmd_send_goal)
    c = asub.add_parser("cancel", parents=[common], help="cancel a goal (all goals if no id)")
    c.add_argument("words", nargs="+", metavar="ACTION [GOAL_ID]", help=f"{KEY_RULE}; goal UUID")
    c.add_argument("--fleet", help="fleet of a relative NAME")
    c.set_defaults(func=cmd_cancel)
    ls = asub.add_parser("list", parents=[common], help="list the actions being served")
    ls.add_argument("fleet", nargs="?", help="only this fleet")
    ls.add_argument("-t", "--show-types", action="store_true", help="show goal types")
    ls.set_defaults(func=cmd_list)
    info = asub.add_parser("info", parents=[common], help="an action's server and its state")
    info.add_argument("words", nargs="+", metavar="ACTION", help=KEY_RULE)
    info.add_argument("--fleet", help="fleet of a relative NAME")
    info.set_defaults(func=cmd_info)

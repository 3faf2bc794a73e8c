"""``grabber topic echo|list|info|hz|pub``: publications, as ``ros2 topic`` shows them."""

from __future__ import annotations

import argparse
import itertools
import statistics
import sys
import threading
import time
from typing import Any

import msgspec
import zenoh

from objectgrabber import discovery
from objectgrabber.bus import codec
from objectgrabber.bus.node import has_subscribers
from objectgrabber.cli.common import (
    EXIT_ERROR_REPLY,
    EXIT_NO_SERVICE,
    EXIT_USAGE,
    KEY_RULE,
    CliExit,
    emit,
    no_more,
    parse_json_arg,
    session,
    split_target,
)
from objectgrabber.cli.node_commands import list_graph
from objectgrabber.cli.output import dumps, readable
from schemas import keys, registry


def _decoded(sample: Any) -> Any:
    data = sample.payload.to_bytes()
    try:
        return codec.decode(data, Any, codec.format_of(sample.encoding))
    except (ValueError, msgspec.MsgspecError):
        return {"raw": data.decode("utf-8", "replace")}


def latched(key: str) -> bool:
    """Whether a late subscriber can ask ``key``'s current value with a query (an action's
    status, the gripper hardware's state): a concrete key ending in one of
    :data:`schemas.keys.LATCHED_SUFFIXES`."""
    return "*" not in key and key.endswith(keys.LATCHED_SUFFIXES)


def is_mirror(key: str) -> bool:
    """Whether ``key`` is under a fleet's JSON mirror (``grabber/<fleet>/json/…``)."""
    chunks = key.split("/")
    return len(chunks) > 2 and chunks[2] == keys.JSON_MIRROR


def current_value(s: zenoh.Session, key: str, timeout: float) -> list[tuple[str, Any]]:
    """The current value of a latched key, asked with a query (nothing if no one answers)."""
    found = []
    for reply in s.get(key, timeout=min(timeout, 2.0)):
        if reply.ok is not None:
            found.append((str(reply.ok.key_expr), _decoded(reply.ok)))
    return found


def cmd_echo(args: argparse.Namespace) -> int:
    """Print publications on a key until ``--count`` messages, ``--duration`` or Ctrl-C."""
    key, rest = split_target(args.words, args.fleet, "topic")
    no_more(rest, "topic")
    received = 0
    done = threading.Event()
    lock = threading.Lock()

    def show(where: str, value: Any) -> None:
        nonlocal received
        with lock:
            if done.is_set():
                return
            received += 1
            if args.json:
                print(dumps({"key": where, "message": value}, compact=True), flush=True)
            else:
                print(f"--- {where}\n{dumps(readable(value, where), compact=False)}", flush=True)
            if args.count and received >= args.count:
                done.set()

    mirrors = is_mirror(key)

    def on_sample(sample: Any) -> None:
        where = str(sample.key_expr)
        if mirrors or not is_mirror(where):  # a wildcard shows each message once
            show(where, _decoded(sample))

    with session(args) as s:
        sub = s.declare_subscriber(key, on_sample)
        try:
            if latched(key):
                for where, value in current_value(s, key, args.timeout):
                    show(where, value)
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
        return EXIT_NO_SERVICE if received == 0 else EXIT_ERROR_REPLY
    return 0


def cmd_list(args: argparse.Namespace) -> int:
    """Every published or subscribed key of the running services (``ros2 topic list``)."""
    return list_graph(args, discovery.topics)


def cmd_info(args: argparse.Namespace) -> int:
    """A topic's type, publishers and subscribers (``ros2 topic info -v``)."""
    key, rest = split_target(args.words, args.fleet, "topic")
    no_more(rest, "topic")
    with session(args) as s:
        table = discovery.topics(discovery.node_infos(s, key.split("/")[1], args.timeout))
    entry = table.get(key)
    if entry is None:
        known = ", ".join(table) or "none"
        raise CliExit(
            EXIT_NO_SERVICE, f"no running service publishes or subscribes to {key}; topics: {known}"
        )
    if args.json:
        emit(args, entry)
        return 0
    print(f"Type: {entry.type or '?'}")
    print(f"Publisher count: {len(entry.providers)}")
    for name in entry.providers:
        print(f"  {name}")
    print(f"Subscription count: {len(entry.users)}")
    for name in entry.users:
        print(f"  {name}")
    fleet, topic = key.split("/", 2)[1:]
    print(f"JSON mirror: {keys.json_mirror_key(fleet, topic)}")
    return 0


class RateMeter:
    """Arrival times of messages, and the rate and period statistics of the last ``window``."""

    def __init__(self, window: int) -> None:
        self.window = window
        self._times: list[float] = []
        self._lock = threading.Lock()

    def arrived(self, when: float) -> None:
        """One message arrived at ``when`` [s, monotonic]."""
        with self._lock:
            self._times.append(when)
            if len(self._times) > self.window + 1:
                del self._times[0]

    def stats(self) -> dict[str, float] | None:
        """``{"rate" [Hz], "min", "max", "std_dev" [s], "window"}`` of the periods, or None
        with fewer than two messages."""
        with self._lock:
            times = list(self._times)
        if len(times) < 2:
            return None
        periods = [b - a for a, b in itertools.pairwise(times)]
        mean = statistics.fmean(periods)
        return {
            "rate": 1.0 / mean if mean > 0 else float("inf"),
            "min": min(periods),
            "max": max(periods),
            "std_dev": statistics.pstdev(periods),
            "window": float(len(periods)),
        }


def cmd_hz(args: argparse.Namespace) -> int:
    """Print the rate of a topic and the min / max / std dev of its period, every second."""
    key, rest = split_target(args.words, args.fleet, "topic")
    no_more(rest, "topic")
    meter = RateMeter(args.window)
    last: dict[str, float] | None = None
    with session(args) as s:
        sub = s.declare_subscriber(key, lambda _sample: meter.arrived(time.monotonic()))
        try:
            deadline = time.monotonic() + args.duration if args.duration else None
            while deadline is None or time.monotonic() < deadline:
                time.sleep(min(1.0, deadline - time.monotonic()) if deadline else 1.0)
                last = meter.stats()
                if last is None:
                    continue
                if args.json:
                    print(dumps({"key": key, **last}, compact=True), flush=True)
                else:
                    print(
                        f"average rate: {last['rate']:.3f}\n"
                        f"\tmin: {last['min']:.3f}s max: {last['max']:.3f}s "
                        f"std dev: {last['std_dev']:.5f}s window: {last['window']:.0f}",
                        flush=True,
                    )
        except KeyboardInterrupt:
            pass
        finally:
            sub.undeclare()
    if last is None:
        print(f"grabber: fewer than two messages on {key}", file=sys.stderr)
        return EXIT_NO_SERVICE
    return 0


def _message_type(s: zenoh.Session, key: str, given: str | None, timeout: float) -> Any:
    """The type to validate a publication with: ``--type``, else what the graph says."""
    name = given
    if name is None and "*" not in key:
        entry = discovery.topics(discovery.node_infos(s, key.split("/")[1], timeout)).get(key)
        name = entry.type if entry is not None and entry.type else None
    if name is None:
        return None
    try:
        return registry.lookup(name)
    except KeyError as exc:
        raise CliExit(EXIT_USAGE, str(exc.args[0])) from exc


def cmd_pub(args: argparse.Namespace) -> int:
    """Publish a JSON message (validated against the topic's type) in msgpack, as services
    publish: once, ``--times`` times, or at ``--rate`` until Ctrl-C."""
    key, rest = split_target(args.words, args.fleet, "topic")
    if "*" in key:
        raise CliExit(EXIT_USAGE, f"publish on one key, not the wildcard {key!r}")
    text = rest[0] if rest else "{}"
    no_more(rest[1:], "message")
    value = parse_json_arg(text, "message")
    times = 1 if args.once else args.times
    with session(args) as s:
        message_type = _message_type(s, key, args.type, args.timeout)
        if message_type is not None:
            try:
                value = msgspec.convert(value, message_type)
            except msgspec.ValidationError as exc:
                raise CliExit(
                    EXIT_USAGE,
                    f"not a {message_type.__name__}: {exc} (`grabber interface show "
                    f"{message_type.__name__}`)",
                ) from exc
        payload = codec.encode(value, codec.WireFormat.MSGPACK)
        pub = s.declare_publisher(key, encoding=codec.MSGPACK)
        try:
            deadline = time.monotonic() + min(args.timeout, 2.0)
            while not has_subscribers(pub) and time.monotonic() < deadline:
                time.sleep(0.01)
            sent = 0
            while True:
                pub.put(payload)
                sent += 1
                if not args.json:
                    shown = dumps(readable(msgspec.to_builtins(value), key), compact=True)
                    print(f"publishing #{sent}: {shown}", flush=True)
                if times and sent >= times:
                    break
                time.sleep(1.0 / args.rate)
        except KeyboardInterrupt:
            pass
        finally:
            pub.undeclare()
    if args.json:
        print(dumps({"key": key, "published": sent}, compact=True), flush=True)
    return 0 if sent else EXIT_ERROR_REPLY


def add_parsers(sub: Any, common: argparse.ArgumentParser) -> None:
    """Register ``grabber topic``."""
    p = sub.add_parser("topic", help="watch, measure and publish publications")
    tsub = p.add_subparsers(dest="topic_command", required=True, metavar="VERB")

    def topic(name: str, help_text: str, extra: str = "") -> argparse.ArgumentParser:
        t = tsub.add_parser(name, parents=[common], help=help_text, description=help_text)
        t.add_argument("words", nargs="+", metavar="TOPIC" + extra, help=KEY_RULE)
        t.add_argument("--fleet", help="fleet of a relative NAME")
        return t

    e = topic("echo", "print the messages published on a key (wildcards allowed)")
    e.add_argument("--count", type=int, default=0, help="stop after N messages")
    e.add_argument("--duration", type=float, default=0.0, help="stop after S seconds")
    e.set_defaults(func=cmd_echo)

    ls = tsub.add_parser("list", parents=[common], help="list the topics of running services")
    ls.add_argument("fleet", nargs="?", help="only this fleet")
    ls.add_argument("-t", "--show-types", action="store_true", help="show message types")
    ls.set_defaults(func=cmd_list)

    topic("info", "a topic's type, publishers and subscribers").set_defaults(func=cmd_info)

    hz = topic("hz", "the rate of a topic and the min / max / std dev of its period")
    hz.add_argument("--window", type=int, default=10000, help="messages to average over")
    hz.add_argument("--duration", type=float, default=0.0, help="stop after S seconds")
    hz.set_defaults(func=cmd_hz)

    pub = topic("pub", "publish a message (JSON) on a key", " [MESSAGE]")
    pub.add_argument("--type", help="message type (default: the topic's, from its services)")
    pub.add_argument("-1", "--once", action="store_true", help="publish once")
    pub.add_argument("-t", "--times", type=int, default=0, help="publish N times")
    pub.add_argument("-r", "--rate", type=float, default=1.0, help="messages per second")
    pub.set_defaults(func=cmd_pub)

"""A service process's runtime: one Zenoh session, its services, publishers and liveliness token.

Every service module's ``main`` is :func:`run_node`: it parses ``--fleet``, ``--fleet-file`` and
``--connect``, opens a client session, lets the service declare what it serves, declares the
liveliness token ``grabber/<fleet>/<name>`` once it is ready, and closes cleanly on SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import msgspec
import zenoh

from compose.fleet import FleetError, FleetSpec, load_fleet
from objectgrabber.bus import codec
from objectgrabber.bus.action import ActionClient, ActionServer, GoalHandle
from objectgrabber.bus.errors import BusError, BusTimeoutError
from objectgrabber.bus.service import Handler, KeyedHandler, Service, ServiceClient
from objectgrabber.bus.session import default_endpoints, open_client
from objectgrabber.bus.shutdown import install_stop_signals
from robots.spec import RobotSpecError
from schemas import keys

log = logging.getLogger(__name__)

#: How long a busy Python thread keeps the GIL while another waits for it [s] (CPython's
#: default 5 ms). A service answers queries on Zenoh's threads while its own threads plan or
#: step the physics; at 5 ms every answer could wait several such slices (a trajectory's
#: acceptance took 5–14 ms). At 0.5 ms the example cycle's dead time drops 20–40 ms on the
#: UR10, and a pick-and-place at --rate max runs faster too (UR10 0.39 → 0.36 s, Baxter
#: 1.44 → 1.25 s of wall clock): the waiting costs more than the extra switches.
SWITCH_INTERVAL = 0.0005


class Publisher:
    """A msgpack publisher on a fleet key."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.key = key
        self._pub = session.declare_publisher(key, encoding=codec.MSGPACK)

    def put(self, message: Any) -> None:
        """Publish a Struct (msgpack)."""
        self._pub.put(codec.encode(message, codec.WireFormat.MSGPACK))

    def close(self) -> None:
        """Undeclare the publisher."""
        self._pub.undeclare()


class Node:
    """One service process on the bus: session, fleet, services and liveliness."""

    def __init__(self, name: str, fleet: str, session: zenoh.Session) -> None:
        self.name = name
        self.fleet = keys.check_name(fleet)
        self.session = session
        self._closables: list[Any] = []
        self._token: zenoh.LivelinessToken | None = None
        self._stop = threading.Event()

    def key(self, relative: str) -> str:
        """``grabber/<fleet>/<relative>``."""
        return keys.service_key(self.fleet, relative)

    def service(
        self,
        relative: str,
        request_type: Any,
        handler: Handler | KeyedHandler,
        **kwargs: Any,
    ) -> Service[Any]:
        """Serve ``request_type`` queries on ``grabber/<fleet>/<relative>``."""
        svc: Service[Any] = Service(
            self.session, self.key(relative), request_type, handler, name=relative, **kwargs
        )
        self._closables.append(svc)
        return svc

    def publisher(self, relative: str) -> Publisher:
        """A msgpack publisher on ``grabber/<fleet>/<relative>``."""
        pub = Publisher(self.session, self.key(relative))
        self._closables.append(pub)
        return pub

    def client(
        self, relative: str, reply_type: Any = Any, timeout: float = 10.0
    ) -> ServiceClient[Any]:
        """A client of the fleet's service ``relative``."""
        return ServiceClient(self.session, self.key(relative), reply_type, timeout=timeout)

    def action_server(
        self,
        relative: str,
        goal_type: Any,
        execute: Callable[[GoalHandle[Any]], Any],
        error_result: Callable[[str], Any],
        *,
        one_at_a_time: bool = True,
        accept: Callable[[Any], str | None] | None = None,
    ) -> ActionServer[Any, Any]:
        """Serve the action ``grabber/<fleet>/<relative>``."""
        server: ActionServer[Any, Any] = ActionServer(
            self.session,
            self.key(relative),
            goal_type,
            execute,
            error_result,
            one_at_a_time=one_at_a_time,
            name=relative,
            accept=accept,
        )
        self._closables.append(server)
        return server

    def action_client(
        self, relative: str, result_type: Any = Any, feedback_type: Any = Any
    ) -> ActionClient[Any, Any]:
        """A client of the fleet's action ``relative``."""
        return ActionClient(self.session, self.key(relative), result_type, feedback_type)

    def add_closable(self, obj: Any) -> None:
        """Close ``obj`` (anything with ``close()``) when the node closes."""
        self._closables.append(obj)

    def alive(self, service: str) -> bool:
        """Whether ``service`` of this fleet has a liveliness token now."""
        replies = self.session.liveliness().get(
            keys.liveliness_key(self.fleet, service), timeout=1.0
        )
        return any(r.ok is not None for r in replies)

    def wait_for(self, services: Sequence[str], timeout: float = 30.0) -> None:
        """Block until every named service is alive; raise naming those still missing."""
        deadline = time.monotonic() + timeout
        missing = list(services)
        while missing:
            missing = [s for s in missing if not self.alive(s)]
            if not missing:
                return
            if time.monotonic() > deadline or self._stop.is_set():
                raise BusTimeoutError(
                    f"{self.name}: after {timeout:.0f} s these services of fleet {self.fleet!r} "
                    f"are still not running: {', '.join(missing)}"
                )
            time.sleep(0.1)

    def param(self, name: str, timeout: float = 30.0) -> Any:
        """Read parameter ``name`` from the fleet's store, waiting (bounded) for the store."""
        self.wait_for(["params"], timeout)
        reply = ServiceClient[Any](self.session, keys.param_key(self.fleet, name)).call(None)
        return reply["value"]

    def ready(self) -> None:
        """Declare the liveliness token: the supervisor and clients now see this service."""
        if self._token is None:
            self._token = self.session.liveliness().declare_token(
                keys.liveliness_key(self.fleet, self.name)
            )
            log.info("%s ready on fleet %s", self.name, self.fleet)

    @property
    def stopping(self) -> bool:
        """True once a shutdown was requested."""
        return self._stop.is_set()

    def shutdown(self) -> None:
        """Ask :meth:`spin` to return."""
        self._stop.set()

    def spin(self) -> None:
        """Block until :meth:`shutdown` (or SIGINT / SIGTERM via :func:`run_node`)."""
        while not self._stop.wait(0.5):
            pass

    def close(self) -> None:
        """Undeclare everything and close the session."""
        self._stop.set()
        if self._token is not None:
            self._token.undeclare()
            self._token = None
        for obj in reversed(self._closables):
            try:
                obj.close()
            except Exception:
                log.exception("%s: closing %r failed", self.name, obj)
        self._closables.clear()
        self.session.close()


def service_argparser(name: str, description: str = "") -> argparse.ArgumentParser:
    """The arguments every service takes: ``--fleet``, ``--fleet-file``, ``--connect``,
    ``--world``."""
    parser = argparse.ArgumentParser(prog=f"python -m services.{name}", description=description)
    parser.add_argument("--fleet", required=True, help="fleet name: keys live under grabber/FLEET/")
    parser.add_argument(
        "--fleet-file",
        help="fleet file (default: compose/FLEET.toml; a renamed fleet passes its file here)",
    )
    parser.add_argument(
        "--connect",
        action="append",
        help="router endpoint (repeatable; default $GRABBER_ZENOH_CONNECT or tcp/127.0.0.1:7447)",
    )
    parser.add_argument(
        "--world",
        help="world file name (robots/worlds/WORLD.toml) or path; default: the fleet file's "
        "`world` (the supervisor passes the same to every service)",
    )
    parser.add_argument("--log-level", default="INFO", help="logging level (default INFO)")
    return parser


def run_node(
    name: str,
    setup: Callable[[Node, FleetSpec, argparse.Namespace], None],
    *,
    description: str = "",
    add_arguments: Callable[[argparse.ArgumentParser], None] | None = None,
    argv: Sequence[str] | None = None,
) -> int:
    """Run a service process: parse args, open the session, ``setup``, declare ready, spin."""
    parser = service_argparser(name, description)
    if add_arguments is not None:
        add_arguments(parser)
    args = parser.parse_args(argv)
    sys.setswitchinterval(SWITCH_INTERVAL)
    logging.basicConfig(
        level=args.log_level.upper(),
        stream=sys.stderr,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        fleet = load_fleet(args.fleet_file or args.fleet)
        if args.world:
            fleet = msgspec.structs.replace(fleet, world=args.world)
        session = open_client(args.connect or default_endpoints())
    except (FleetError, RobotSpecError, BusError) as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        return 2
    node = Node(name, args.fleet, session)
    install_stop_signals(name, node.shutdown)
    try:
        setup(node, fleet, args)
        node.ready()
        node.spin()
    except BusError as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        return 1
    finally:
        node.close()
    return 0

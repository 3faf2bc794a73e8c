"""A service process on the bus: one Zenoh session, its services, publishers, subscribers and
liveliness token.

The bus knows nothing of fleet files or robots: a service's ``main``
(:func:`services.runtime.run_node`) reads the fleet file and hands the :class:`Node` its name,
fleet and the services it depends on.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import zenoh

from objectgrabber.bus import codec
from objectgrabber.bus.action import ActionServer, GoalHandle
from objectgrabber.bus.errors import BusTimeoutError
from objectgrabber.bus.service import Handler, KeyedHandler, Service, ServiceClient
from objectgrabber.bus.subscriber import LatestSubscriber, RecentSubscriber, Subscriber
from schemas import keys
from schemas.introspection import Endpoint, NodeInfo, type_name

log = logging.getLogger(__name__)

T = TypeVar("T")


def has_subscribers(publisher: zenoh.Publisher) -> bool:
    """Whether any subscriber matches ``publisher``'s key now (≈ 3 µs)."""
    status: Any = publisher.matching_status  # a MatchingStatus at run time (the stub says bool)
    return bool(status.matching)


class Publisher:
    """A msgpack publisher on a fleet key, with an optional JSON mirror on ``mirror_key``
    that encodes and publishes only while something subscribes to it."""

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        message_type: Any = None,
        mirror_key: str | None = None,
    ) -> None:
        self.key = key
        #: The published message type's name (from ``message_type``, else the first message).
        self.type_name = type_name(message_type)
        self._pub = session.declare_publisher(key, encoding=codec.MSGPACK)
        self._mirror = (
            session.declare_publisher(mirror_key, encoding=codec.JSON) if mirror_key else None
        )

    def put(self, message: Any) -> None:
        """Publish a Struct (msgpack; JSON on the mirror too while it has a subscriber)."""
        if not self.type_name:
            self.type_name = type_name(type(message))
        self._pub.put(codec.encode(message, codec.WireFormat.MSGPACK))
        if self._mirror is not None and self.mirror_watched:
            self._mirror.put(codec.encode(message, codec.WireFormat.JSON))

    @property
    def mirror_watched(self) -> bool:
        """Whether something subscribes to the JSON mirror now."""
        return self._mirror is not None and has_subscribers(self._mirror)

    def close(self) -> None:
        """Undeclare the publisher (and its mirror)."""
        self._pub.undeclare()
        if self._mirror is not None:
            self._mirror.undeclare()


class Node:
    """One service process on the bus: session, fleet, services and liveliness."""

    def __init__(
        self, name: str, fleet: str, session: zenoh.Session, depends: Sequence[str] = ()
    ) -> None:
        self.name = name
        self.fleet = keys.check_name(fleet)
        self.session = session
        #: The fleet's services this one needs running (the fleet file's ``depends``).
        self.depends = tuple(depends)
        self._closables: list[Any] = []
        self._token: zenoh.LivelinessToken | None = None
        self._info_queryable: zenoh.Queryable[None] | None = None
        self._stop = threading.Event()
        self._publishers: list[tuple[str, Publisher]] = []
        self._info = NodeInfo(self.name, self.fleet)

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
        self._info.services.append(Endpoint(relative, type_name(request_type)))
        self._closables.append(svc)
        return svc

    def publisher(self, relative: str, message_type: Any = None) -> Publisher:
        """A msgpack publisher on ``grabber/<fleet>/<relative>``, mirrored in JSON on
        ``grabber/<fleet>/json/<relative>`` for as long as something subscribes there."""
        pub = Publisher(
            self.session,
            self.key(relative),
            message_type,
            mirror_key=keys.json_mirror_key(self.fleet, relative),
        )
        self._publishers.append((relative, pub))
        self._closables.append(pub)
        return pub

    def subscriber(
        self,
        relative: str,
        message_type: type[T],
        callback: Callable[[T], None] | None = None,
    ) -> Subscriber[T]:
        """A typed subscriber of ``grabber/<fleet>/<relative>`` (see :class:`Subscriber`)."""
        sub = Subscriber(self.session, self.key(relative), message_type, callback)
        self._info.subscribers.append(Endpoint(relative, type_name(message_type)))
        self._closables.append(sub)
        return sub

    def latest_subscriber(self, relative: str, message_type: type[T]) -> LatestSubscriber[T]:
        """A subscriber of ``grabber/<fleet>/<relative>`` that keeps only the newest message
        (see :class:`LatestSubscriber`)."""
        sub = LatestSubscriber(self.session, self.key(relative), message_type)
        self._info.subscribers.append(Endpoint(relative, type_name(message_type)))
        self._closables.append(sub)
        return sub

    def recent_subscriber(
        self, relative: str, message_type: type[T], depth: int
    ) -> RecentSubscriber[T]:
        """A subscriber of ``grabber/<fleet>/<relative>`` that keeps the newest ``depth``
        messages (see :class:`RecentSubscriber`)."""
        sub = RecentSubscriber(self.session, self.key(relative), message_type, depth)
        self._info.subscribers.append(Endpoint(relative, type_name(message_type)))
        self._closables.append(sub)
        return sub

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
        code_field: str | None = None,
    ) -> ActionServer[Any, Any]:
        """Serve the action ``grabber/<fleet>/<relative>`` (``code_field``: the result's
        success code, by default ``return_code`` or ``error_code``)."""
        server: ActionServer[Any, Any] = ActionServer(
            self.session,
            self.key(relative),
            goal_type,
            execute,
            error_result,
            one_at_a_time=one_at_a_time,
            name=relative,
            accept=accept,
            code_field=code_field,
        )
        self._info.actions.append(Endpoint(relative, type_name(goal_type)))
        self._closables.append(server)
        return server

    def add_closable(self, obj: Any) -> None:
        """Close ``obj`` when the node closes: anything with ``close()``, or a Zenoh
        declaration with ``undeclare()`` (a subscriber has no ``close()`` on zenoh 1.10)."""
        self._closables.append(obj)

    def alive(self, service: str) -> bool:
        """Whether ``service`` of this fleet has a liveliness token now."""
        replies = self.session.liveliness().get(
            keys.liveliness_key(self.fleet, service), timeout=1.0
        )
        return any(r.ok is not None for r in replies)

    def wait_for(self, services: Sequence[str], timeout: float = 30.0) -> None:
        """Block until every named service is alive; raise naming those still missing.

        Listens to the services' liveliness tokens (with history, so tokens declared before
        the call count) and returns at the first moment all are there."""
        wanted = {keys.liveliness_key(self.fleet, s): s for s in services}
        if not wanted:
            return
        present: set[str] = set()
        changed = threading.Condition()

        def on_token(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            if key not in wanted:
                return
            with changed:
                if sample.kind == zenoh.SampleKind.PUT:
                    present.add(key)
                else:
                    present.discard(key)
                changed.notify_all()

        deadline = time.monotonic() + timeout
        listener = self.session.liveliness().declare_subscriber(
            f"{keys.fleet_prefix(self.fleet)}/*", on_token, history=True
        )
        try:
            with changed:
                while len(present) < len(wanted):
                    left = deadline - time.monotonic()
                    if left <= 0 or self._stop.is_set():
                        missing = sorted(s for k, s in wanted.items() if k not in present)
                        raise BusTimeoutError(
                            f"{self.name}: after {timeout:.0f} s these services of fleet "
                            f"{self.fleet!r} are still not running: {', '.join(missing)}"
                        )
                    changed.wait(min(left, 0.1))
        finally:
            listener.undeclare()

    def wait_for_dependencies(self, timeout: float = 60.0) -> None:
        """Block until every service in :attr:`depends` is alive (bounded by ``timeout`` [s])."""
        self.wait_for(self.depends, timeout)

    def param(self, name: str, timeout: float = 30.0) -> Any:
        """Read parameter ``name`` from the fleet's store, waiting (bounded) for the store."""
        self.wait_for([keys.PARAMS], timeout)
        reply = ServiceClient[Any](self.session, keys.param_key(self.fleet, name)).call(None)
        return reply["value"]

    def info(self) -> NodeInfo:
        """What this service declares (its publishers' types as known so far)."""
        publishers = [Endpoint(relative, pub.type_name) for relative, pub in self._publishers]
        return NodeInfo(
            self.name,
            self.fleet,
            list(self._info.services),
            list(self._info.actions),
            publishers,
            list(self._info.subscribers),
        )

    def _on_info_query(self, query: zenoh.Query) -> None:
        with query:
            try:
                fmt = codec.format_of(query.encoding)
            except codec.UnsupportedEncodingError:
                fmt = codec.WireFormat.JSON
            query.reply(
                keys.node_info_key(self.fleet, self.name),
                codec.encode(self.info(), fmt),
                encoding=fmt.value,
            )

    def ready(self) -> None:
        """Declare the liveliness token and the node-info queryable: the supervisor and
        clients now see this service."""
        if self._info_queryable is None:
            self._info_queryable = self.session.declare_queryable(
                keys.node_info_key(self.fleet, self.name), self._on_info_query
            )
        if self._token is None:
            # logged first: whoever sees the token (the supervisor, a test reading the log
            # once the service is ready) finds the line already written
            log.info("%s ready on fleet %s", self.name, self.fleet)
            self._token = self.session.liveliness().declare_token(
                keys.liveliness_key(self.fleet, self.name)
            )

    @property
    def stopping(self) -> bool:
        """True once a shutdown was requested."""
        return self._stop.is_set()

    def shutdown(self) -> None:
        """Ask :meth:`spin` to return."""
        self._stop.set()

    def spin(self) -> None:
        """Block until :meth:`shutdown` (or SIGINT / SIGTERM)."""
        while not self._stop.wait(0.5):
            pass

    def close(self) -> None:
        """Undeclare everything and close the session."""
        self._stop.set()
        if self._token is not None:
            self._token.undeclare()
            self._token = None
        if self._info_queryable is not None:
            self._info_queryable.undeclare()
            self._info_queryable = None
        for obj in reversed(self._closables):
            try:
                closer = getattr(obj, "close", None) or obj.undeclare
                closer()
            except Exception:
                log.exception("%s: closing %r failed", self.name, obj)
        self._closables.clear()
        self.session.close()

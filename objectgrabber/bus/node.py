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
from objectgrabber.bus.subscriber import Subscriber
from schemas import keys

log = logging.getLogger(__name__)

T = TypeVar("T")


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

    def subscriber(
        self,
        relative: str,
        message_type: type[T],
        callback: Callable[[T], None] | None = None,
    ) -> Subscriber[T]:
        """A typed subscriber of ``grabber/<fleet>/<relative>`` (see :class:`Subscriber`)."""
        sub = Subscriber(self.session, self.key(relative), message_type, callback)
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

    def wait_for_dependencies(self, timeout: float = 60.0) -> None:
        """Block until every service in :attr:`depends` is alive (bounded by ``timeout`` [s])."""
        self.wait_for(self.depends, timeout)

    def param(self, name: str, timeout: float = 30.0) -> Any:
        """Read parameter ``name`` from the fleet's store, waiting (bounded) for the store."""
        self.wait_for([keys.PARAMS], timeout)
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
        """Block until :meth:`shutdown` (or SIGINT / SIGTERM)."""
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
                closer = getattr(obj, "close", None) or obj.undeclare
                closer()
            except Exception:
                log.exception("%s: closing %r failed", self.name, obj)
        self._closables.clear()
        self.session.close()

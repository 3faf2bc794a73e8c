"""Services: a Zenoh queryable that validates with msgspec, and its client.

A :class:`Service` decodes each query by its encoding (msgpack, JSON, or JSON when none is set),
validates it against the request type, calls the handler and replies in the request's encoding.
Every failure is answered with ``reply_err`` carrying ``{"code", "message"}``; the service keeps
serving. A wildcard query (``grabber/F/**``) reaches every queryable it matches: services refuse
it (``invalid_request``) instead of running, so that a stray ``z_get`` cannot reset the world,
cancel goals or switch the vacuum off. Cheap handlers answer inline on the queryable's own
thread; slow ones run on a worker so Zenoh's callback thread stays free.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Generic, TypeVar

import msgspec
import zenoh

from objectgrabber.bus import codec
from objectgrabber.bus.errors import NoServiceError, ServiceError
from schemas.codes import ErrorCode
from schemas.errors import ErrorReply

log = logging.getLogger(__name__)

#: Queries a polled service's channel holds; more wait in Zenoh (back-pressure).
POLLED_CAPACITY = 256

Req = TypeVar("Req")
Rep = TypeVar("Rep")

#: A handler: the decoded request in, a reply out; raise ServiceError for a structured error.
Handler = Callable[[Any], Any]
#: A keyed handler also gets the query's key expression (for wildcard services such as params).
KeyedHandler = Callable[[str, Any], Any]


class Service(Generic[Req]):
    """A validated request/reply service on one key expression.

    ``request_type`` is a msgspec Struct (or any msgspec type). ``workers`` > 0 runs the handler
    on that many worker threads instead of the queryable's callback thread; ``dispatch`` hands
    each query's whole handling (decode, handler, reply) to a callable that runs it now or on
    another thread (the executor's simulation thread, between two steps).

    ``polled``: queries wait in a Zenoh channel (no Python runs when one arrives) and are
    answered by :meth:`serve_pending` on the thread that calls it, or by the service's own pump
    thread while :meth:`pump` lets it run (the default). For a process whose busy thread would
    otherwise make every query wait for the interpreter's lock: it answers them itself.
    """

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        request_type: Any,
        handler: Handler | KeyedHandler,
        *,
        keyed: bool = False,
        workers: int = 0,
        dispatch: Callable[[Callable[[], None]], None] | None = None,
        polled: bool = False,
        max_payload: int = codec.MAX_PAYLOAD,
        name: str | None = None,
    ) -> None:
        self.key = key
        self.name = name or key
        self._request_type = request_type
        self._handler = handler
        self._keyed = keyed
        self._max_payload = max_payload
        self._pool = (
            ThreadPoolExecutor(max_workers=workers, thread_name_prefix=f"svc-{self.name}")
            if workers > 0
            else None
        )
        self._dispatch = dispatch
        self.calls = 0
        self.errors = 0
        self._lock = threading.Lock()
        self._closed = False
        self._pump_runs = threading.Event()
        self._pump_runs.set()
        self._pump: threading.Thread | None = None
        self._queryable: Any
        if polled:
            self._queryable = session.declare_queryable(
                key, zenoh.handlers.FifoChannel(POLLED_CAPACITY)
            )
            self._channel: Any = self._queryable.handler
            self._pump = threading.Thread(
                target=self._run_pump, name=f"pump-{self.name}", daemon=True
            )
            self._pump.start()
        else:
            self._queryable = session.declare_queryable(key, self._on_query)

    def close(self) -> None:
        """Stop serving."""
        self._closed = True
        self._queryable.undeclare()
        if self._pump is not None:
            self._pump_runs.set()  # the pump thread ends: its channel is closed
            self._pump.join(1.0)
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)

    def serve_pending(self) -> None:
        """Answer the queries waiting in a polled service's channel, on this thread; returns
        at once when none waits, or when the service is closed."""
        while not self._closed:
            try:
                query = self._channel.try_recv()
            except zenoh.ZError:
                if self._closed:
                    return  # closed meanwhile: the channel with it
                raise
            if query is None:
                return
            self._serve(query)

    def pump(self, run: bool) -> None:
        """Whether a polled service's own thread answers queries as they come (it finishes
        the wait under way, if any, before it stops)."""
        if run:
            self._pump_runs.set()
        else:
            self._pump_runs.clear()

    def _run_pump(self) -> None:
        while True:
            self._pump_runs.wait()
            if self._closed:
                return
            try:
                query = self._channel.recv()  # waits without holding the interpreter's lock
            except zenoh.ZError:
                if self._closed:
                    return  # undeclared: the channel is closed
                raise
            self._on_query(query)

    def _on_query(self, query: zenoh.Query) -> None:
        if self._pool is not None:
            self._pool.submit(self._serve, query)
        elif self._dispatch is not None:
            self._dispatch(lambda: self._serve(query))
        else:
            self._serve(query)

    def _serve(self, query: zenoh.Query) -> None:
        fmt = codec.WireFormat.JSON
        with self._lock:
            self.calls += 1
        try:
            fmt = codec.format_of(query.encoding)
            if "*" in str(query.key_expr):
                raise ServiceError(
                    ErrorCode.INVALID_REQUEST,
                    f"{self.name} answers queries on its own key only, not the wildcard "
                    f"{str(query.key_expr)!r}: name the service",
                )
            payload = query.payload
            data = payload.to_bytes() if payload is not None else b""
            if len(data) > self._max_payload:
                raise ServiceError(
                    ErrorCode.INVALID_REQUEST,
                    f"payload of {len(data)} bytes exceeds the limit of {self._max_payload} bytes",
                )
            request = codec.decode(data, self._request_type, fmt)
            if self._keyed:
                reply = self._handler(str(query.key_expr), request)  # type: ignore[call-arg]
            else:
                reply = self._handler(request)  # type: ignore[call-arg]
            query.reply(
                query.key_expr, codec.encode(reply, fmt), encoding=codec.zenoh_encoding(fmt)
            )
        except ServiceError as exc:
            self._reply_err(query, fmt, exc.code, exc.message)
        except codec.UnsupportedEncodingError as exc:
            self._reply_err(query, fmt, ErrorCode.INVALID_REQUEST, str(exc))
        except (msgspec.DecodeError, msgspec.ValidationError, RecursionError) as exc:
            self._reply_err(query, fmt, ErrorCode.INVALID_REQUEST, _describe_decode_error(exc))
        except Exception as exc:  # a bug in a handler: report it, log it, keep serving
            log.exception("%s: handler failed", self.name)
            self._reply_err(query, fmt, ErrorCode.INTERNAL, f"{type(exc).__name__}: {exc}")
        finally:
            query.drop()

    def _reply_err(self, query: zenoh.Query, fmt: codec.WireFormat, code: str, msg: str) -> None:
        with self._lock:
            self.errors += 1
        query.reply_err(
            codec.encode(ErrorReply(code, msg), fmt), encoding=codec.zenoh_encoding(fmt)
        )


def _describe_decode_error(exc: Exception) -> str:
    if isinstance(exc, RecursionError):
        return "payload is nested too deeply"
    text = str(exc)
    if isinstance(exc, msgspec.DecodeError):
        return f"payload could not be decoded: {text}"
    return text


def decode_error_reply(data: bytes, encoding: object) -> ServiceError:
    """Turn an error reply payload into a :class:`ServiceError` (any encoding, never raises)."""
    try:
        fmt = codec.format_of(encoding)
        err = codec.decode(data, ErrorReply, fmt)
        return ServiceError(err.code, err.message)
    except (ValueError, msgspec.MsgspecError):
        return ServiceError(ErrorCode.INTERNAL, data.decode("utf-8", "replace")[:500])


class ServiceClient(Generic[Rep]):
    """Calls a service and decodes its reply as ``reply_type`` (default: plain objects)."""

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        reply_type: Any = Any,
        *,
        timeout: float = 10.0,
        fmt: codec.WireFormat = codec.WireFormat.MSGPACK,
    ) -> None:
        self.key = key
        self.timeout = timeout
        self._session = session
        self._reply_type = reply_type
        self._fmt = fmt

    def call(self, request: Any = None, *, timeout: float | None = None) -> Rep:
        """Send ``request`` (a Struct, a dict, or None for no payload) and return the reply.

        Raises :class:`ServiceError` for an error reply and :class:`NoServiceError` if nothing
        answered within the timeout [s].
        """
        return self.request(request, timeout=timeout).result()

    def request(self, request: Any = None, *, timeout: float | None = None) -> PendingReply[Rep]:
        """Send ``request`` now and return at once; :meth:`PendingReply.result` waits for the
        reply (several requests in flight at once cost about one round trip)."""
        kwargs: dict[str, Any] = {"timeout": self.timeout if timeout is None else timeout}
        if request is not None:
            kwargs["payload"] = codec.encode(request, self._fmt)
            kwargs["encoding"] = codec.zenoh_encoding(self._fmt)
        replies = self._session.get(codec.key_expr(self.key), **kwargs)
        return PendingReply(self.key, replies, self._reply_type)


class PendingReply(Generic[Rep]):
    """A request in flight (see :meth:`ServiceClient.request`)."""

    def __init__(self, key: str, replies: Any, reply_type: Any) -> None:
        self._key = key
        self._replies = replies
        self._reply_type = reply_type

    def result(self) -> Rep:
        """The reply; :class:`ServiceError` for an error reply, :class:`NoServiceError` if
        nothing answered within the request's timeout."""
        for reply in self._replies:
            if reply.ok is not None:
                sample = reply.ok
                fmt = codec.format_of(sample.encoding)
                decoded: Rep = codec.decode(sample.payload.to_bytes(), self._reply_type, fmt)
                return decoded
            err = reply.err
            assert err is not None
            raise decode_error_reply(err.payload.to_bytes(), err.encoding)
        raise NoServiceError(self._key)

"""Actions with ROS 2 semantics over Zenoh (keys under ``<action>/_action/``).

* ``send_goal``: ``{"goal_id", "goal"}`` → ``{"goal_id", "accepted", "reason"}`` (a one-at-a-time
  server answers a second goal ``accepted: false, reason: "busy"``).
* ``get_result``: ``{"goal_id"}``, held until the goal ends → ``{"goal_id", "status", "result"}``;
  an unknown id is the error ``unknown_goal``. Results are kept for :data:`RESULT_RETENTION` s.
* ``cancel_goal``: ``{"goal_id"}`` (``""`` = all) → ``{"return_code", "goals_canceling"}``.
* ``feedback/<goal_id>`` and ``status`` publications (``status`` carries the goals whose
  status changed; a query on ``status`` answers every goal kept); a liveliness token
  ``_action/server`` lets clients notice a server that dies mid-goal.
* Nothing runs for a client that has given up: a goal carries the ``deadline`` by which it must
  be accepted (a goal that queued in a frozen server arrives late and is refused), and the
  client's liveliness token ``_action/client/<id>``; a running goal whose client token
  disappears (the client died, froze past its lease or lost the router) is cancelled.
"""

from __future__ import annotations

import collections
import logging
import queue
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Annotated, Any, Generic, TypeVar

import msgspec
import zenoh
import zenoh.handlers

from objectgrabber.bus import codec
from objectgrabber.bus.errors import (
    BusTimeoutError,
    GoalInterrupted,
    GoalRejectedError,
    NoServiceError,
    ServerGoneError,
    ServiceError,
)
from objectgrabber.bus.service import Service, ServiceClient, decode_error_reply
from schemas import keys
from schemas.action import (
    CancelReply,
    ClientId,
    FeedbackMessage,
    GoalId,
    GoalIdRequest,
    GoalStatusEntry,
    ResultReply,
    SendGoalReply,
    SendGoalRequest,
    StatusMessage,
)
from schemas.codes import CancelReturn, ErrorCode, GoalStatus
from schemas.sim import Empty

log = logging.getLogger(__name__)

Goal = TypeVar("Goal")
Result = TypeVar("Result")

#: Longest wait for a goal's feedback still on its way when its result arrived [s].
FEEDBACK_GRACE = 0.2
#: How long finished goals' results are kept [s] (ROS 2 keeps them ≥ 60 s by default here).
RESULT_RETENTION = 120.0
_TERMINAL = (GoalStatus.SUCCEEDED, GoalStatus.CANCELED, GoalStatus.ABORTED)
#: Longest wait for a goal's acceptance by default [s]: a goal not accepted by then is refused
#: by the server (see :class:`schemas.action.SendGoalRequest`'s ``deadline``).
ACCEPT_TIMEOUT = 10.0


def new_goal_id() -> str:
    """A fresh lowercase 36-character UUID."""
    return str(uuid.uuid4())


def result_code(result: Any, field: str | None = None) -> int:
    """The success code of a result (0 = success): its field ``field``, or by default
    ``return_code`` or ``error_code``."""
    for name in (field,) if field else ("return_code", "error_code"):
        if hasattr(result, name):
            return int(getattr(result, name))
        if isinstance(result, dict) and name in result:
            return int(result[name])
    return 0


class _TypedSendGoalRequest(msgspec.Struct, Generic[Goal], forbid_unknown_fields=True):
    """:class:`~schemas.action.SendGoalRequest` as a server decodes it: the same fields,
    ``goal`` decoded straight into the action's goal type in the same pass (not into plain
    objects first, then converted); a request without ``goal`` leaves it unset."""

    goal_id: GoalId
    goal: Goal | msgspec.UnsetType = msgspec.UNSET
    deadline: Annotated[float, msgspec.Meta(ge=0.0)] = 0.0
    client_id: ClientId = ""


class _TypedResultReply(msgspec.Struct, Generic[Result]):
    """:class:`~schemas.action.ResultReply` as a client decodes it: ``result`` straight into
    the action's result type in the same pass."""

    goal_id: str
    status: int
    result: Result
    feedback_count: int = 0


#: How long an idle goal worker waits for the next goal before it ends [s].
WORKER_IDLE = 30.0


class _GoalWorkers:
    """Threads that run goals, kept between goals: a goal is handed to an idle worker (or a
    new one when none is idle) instead of starting a thread per goal, whose start the
    send_goal reply waited for (0.25 ms a goal). Any number run at once; a worker idle for
    :data:`WORKER_IDLE` s ends."""

    def __init__(self, name: str) -> None:
        self._name = name
        self._tasks: queue.SimpleQueue[tuple[Callable[[Any], None], Any]] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._idle = 0  # workers waiting for a task that no submitted task has claimed yet

    def submit(self, fn: Callable[[Any], None], arg: Any) -> None:
        """Run ``fn(arg)`` on a worker now."""
        with self._lock:
            spawn = self._idle == 0
            if not spawn:
                self._idle -= 1
        self._tasks.put((fn, arg))
        if spawn:
            threading.Thread(target=self._work, name=f"{self._name}-goals", daemon=True).start()

    def _work(self) -> None:
        while True:
            try:
                fn, arg = self._tasks.get(timeout=WORKER_IDLE)
            except queue.Empty:
                with self._lock:
                    if self._idle > 0:  # nobody counts on this worker: end it
                        self._idle -= 1
                        return
                continue  # a task was promised to a waiting worker: it is on its way
            try:
                fn(arg)
            except Exception:  # reported like an uncaught exception in a thread; next goal
                log.exception("%s: a goal's worker failed", self._name)
            with self._lock:
                self._idle += 1


@dataclass
class _GoalRecord:
    goal_id: str
    goal: Any
    status: GoalStatus = GoalStatus.ACCEPTED
    result: Any = None
    finished_at: float = 0.0
    cancel_event: threading.Event = field(default_factory=threading.Event)
    waiters: list[tuple[zenoh.Query, codec.WireFormat]] = field(default_factory=list)
    after: list[Callable[[], None]] = field(default_factory=list)
    feedback_count: int = 0
    client_id: str = ""


class GoalHandle(Generic[Goal]):
    """What an execute callback gets: the goal, feedback publishing and cancel requests."""

    def __init__(self, server: ActionServer[Goal, Any], record: _GoalRecord) -> None:
        self._server = server
        self._record = record

    @property
    def goal_id(self) -> str:
        """The client's goal UUID."""
        return self._record.goal_id

    @property
    def goal(self) -> Goal:
        """The decoded goal."""
        return self._record.goal

    @property
    def cancel_requested(self) -> bool:
        """True once a client asked to cancel this goal."""
        return self._record.cancel_event.is_set()

    @property
    def cancel_event(self) -> threading.Event:
        """Set when a client asks to cancel (wait on it instead of polling)."""
        return self._record.cancel_event

    def publish_feedback(self, feedback: Any) -> None:
        """Publish ``feedback/<goal_id>``."""
        self._server.publish_feedback(self._record.goal_id, feedback)

    def after_result(self, fn: Callable[[], None]) -> None:
        """Call ``fn()`` once the goal's result is replied and its status published (work the
        client need not wait for, such as a log line)."""
        self._record.after.append(fn)


class ActionServer(Generic[Goal, Result]):
    """Serves one action; ``execute`` runs each accepted goal on a worker thread.

    ``execute(handle)`` returns the result; it should check ``handle.cancel_requested`` and
    return early when set. ``error_result(message)`` builds the result of a goal whose execute
    raised. A goal ends CANCELED if cancel was requested, else SUCCEEDED when its result's code
    is 0, else ABORTED.
    """

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        goal_type: type[Goal],
        execute: Callable[[GoalHandle[Goal]], Result],
        error_result: Callable[[str], Result],
        *,
        one_at_a_time: bool = True,
        name: str | None = None,
        accept: Callable[[Goal], str | None] | None = None,
        code_field: str | None = None,
    ) -> None:
        self.key = key
        self._accept = accept
        self._code_field = code_field
        self.name = name or key
        self._session = session
        self._goal_type = goal_type
        self._execute = execute
        self._error_result = error_result
        self._one_at_a_time = one_at_a_time
        self._goals: dict[str, _GoalRecord] = {}
        #: Goals still running, and finished ones in the order they finished (for pruning):
        #: no per-goal work grows with the results kept.
        self._active: dict[str, _GoalRecord] = {}
        self._finished: collections.deque[_GoalRecord] = collections.deque()
        self._lock = threading.Lock()
        self._workers = _GoalWorkers(self.name)
        self._status_pub = session.declare_publisher(
            keys.action_key(key, keys.STATUS), encoding=codec.MSGPACK
        )
        self._services: list[Service[Any]] = [
            Service(
                session,
                keys.action_key(key, keys.SEND_GOAL),
                # the goal decoded into goal_type with its envelope, in one pass
                _TypedSendGoalRequest[goal_type],  # type: ignore[valid-type]
                self._send_goal,
                name=f"{self.name}/send_goal",
            ),
            Service(
                session,
                keys.action_key(key, keys.CANCEL_GOAL),
                GoalIdRequest,
                self._cancel,
                name=f"{self.name}/cancel_goal",
            ),
            Service(
                session,
                keys.action_key(key, keys.STATUS),
                Empty,
                lambda _request: self.status(),
                name=f"{self.name}/status",
            ),
        ]
        self._result_q = session.declare_queryable(
            keys.action_key(key, keys.GET_RESULT), self._get_result
        )
        self._clients = session.liveliness().declare_subscriber(
            keys.action_key(key, f"{keys.CLIENT}/*"), self._on_client_token
        )
        self._token = session.liveliness().declare_token(keys.action_key(key, keys.SERVER))

    # ---- queries -------------------------------------------------------------------------
    def _send_goal(self, request: _TypedSendGoalRequest[Goal]) -> SendGoalReply:
        goal = request.goal
        if goal is msgspec.UNSET:  # no goal in the request: the goal type's defaults
            try:
                goal = msgspec.convert({}, self._goal_type)
            except msgspec.ValidationError as exc:
                raise ServiceError(ErrorCode.INVALID_REQUEST, f"goal: {exc}") from exc
        if request.deadline and time.time() > request.deadline:
            late = time.time() - request.deadline
            log.warning(
                "%s: goal %s arrived %.2f s late: refused", self.name, request.goal_id, late
            )
            return SendGoalReply(
                request.goal_id,
                False,
                f"expired: arrived {late:.2f} s after its deadline (the client gave up)",
            )
        with self._lock:
            self._prune()
            if request.goal_id in self._goals:
                return SendGoalReply(request.goal_id, False, "duplicate goal_id")
            if self._one_at_a_time and self._active:
                return SendGoalReply(request.goal_id, False, "busy")
            reason = self._accept(goal) if self._accept is not None else None
            if reason:
                return SendGoalReply(request.goal_id, False, reason)
            record = _GoalRecord(request.goal_id, goal, client_id=request.client_id)
            self._goals[request.goal_id] = record
            self._active[request.goal_id] = record
        self._publish_status([record])
        self._workers.submit(self._run, record)
        return SendGoalReply(request.goal_id, True, "")

    def _get_result(self, query: zenoh.Query) -> None:
        fmt = codec.WireFormat.JSON
        try:
            fmt = codec.format_of(query.encoding)
            payload = query.payload
            request = codec.decode(payload.to_bytes() if payload else b"", GoalIdRequest, fmt)
            with self._lock:
                record = self._goals.get(request.goal_id)
                if record is not None and record.status not in _TERMINAL:
                    record.waiters.append((query, fmt))
                    return  # held: answered when the goal ends
            if record is None:
                raise ServiceError(ErrorCode.UNKNOWN_GOAL, f"no goal {request.goal_id!r}")
            self._reply_result(query, fmt, record)
        except ServiceError as exc:
            _reply_error(query, fmt, exc.code, exc.message)
        except (msgspec.DecodeError, msgspec.ValidationError, ValueError) as exc:
            _reply_error(query, fmt, ErrorCode.INVALID_REQUEST, str(exc))
        query.drop()

    def _cancel(self, request: GoalIdRequest) -> CancelReply:
        with self._lock:
            if request.goal_id == "":
                targets = list(self._active.values())
            else:
                record = self._goals.get(request.goal_id)
                if record is None:
                    return CancelReply(CancelReturn.ERROR_UNKNOWN_GOAL_ID, [])
                if record.status in _TERMINAL:
                    return CancelReply(CancelReturn.ERROR_GOAL_TERMINATED, [])
                targets = [record]
            for record in targets:
                record.cancel_event.set()
                record.status = GoalStatus.CANCELING
        self._publish_status(targets)
        return CancelReply(CancelReturn.ERROR_NONE, [g.goal_id for g in targets])

    def _on_client_token(self, sample: zenoh.Sample) -> None:
        """A client's token vanished: cancel the goals it is still waiting for."""
        if sample.kind != zenoh.SampleKind.DELETE:
            return
        client_id = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._lock:
            orphans = [g for g in self._active.values() if g.client_id == client_id]
            for record in orphans:
                record.cancel_event.set()
                record.status = GoalStatus.CANCELING
        if orphans:
            log.warning(
                "%s: client %s is gone: cancelling %s",
                self.name,
                client_id,
                ", ".join(g.goal_id for g in orphans),
            )
            self._publish_status(orphans)

    # ---- execution -----------------------------------------------------------------------
    def _run(self, record: _GoalRecord) -> None:
        with self._lock:
            if record.status == GoalStatus.ACCEPTED:
                record.status = GoalStatus.EXECUTING
        self._publish_status([record])
        try:
            result = self._execute(GoalHandle(self, record))
        except Exception as exc:
            log.exception("%s: goal %s failed", self.name, record.goal_id)
            result = self._error_result(f"{type(exc).__name__}: {exc}")
        with self._lock:
            if record.cancel_event.is_set():
                record.status = GoalStatus.CANCELED
            elif result_code(result, self._code_field) == 0:
                record.status = GoalStatus.SUCCEEDED
            else:
                record.status = GoalStatus.ABORTED
            record.result = result
            record.finished_at = time.monotonic()
            self._active.pop(record.goal_id, None)
            self._finished.append(record)
            waiters, record.waiters = record.waiters, []
        # The final status before the result, as before. With the result first (0.03-0.05 ms
        # sooner) test_cart_move's chain test failed in 2 runs of 10 (0 of 4 before): cart_move
        # read the arm a step before the executor's end; suspected: an executor's result
        # overtaking its last joint_states.
        self._publish_status([record])
        for query, fmt in waiters:
            self._reply_result(query, fmt, record)
            query.drop()
        after, record.after = record.after, []
        for fn in after:
            try:
                fn()
            except Exception:  # reported like a failed goal's worker; the others still run
                log.exception(
                    "%s: goal %s: a call after its result failed", self.name, record.goal_id
                )

    def _reply_result(self, query: zenoh.Query, fmt: codec.WireFormat, rec: _GoalRecord) -> None:
        reply = ResultReply(rec.goal_id, int(rec.status), rec.result, rec.feedback_count)
        query.reply(query.key_expr, codec.encode(reply, fmt), encoding=codec.zenoh_encoding(fmt))

    def publish_feedback(self, goal_id: str, feedback: Any) -> None:
        """Publish feedback for a goal, numbered (so that a client can tell, when the result
        arrives, whether all of the goal's feedback has reached it)."""
        with self._lock:
            record = self._goals.get(goal_id)
            seq = 0
            if record is not None:
                record.feedback_count += 1
                seq = record.feedback_count
        self._session.put(
            keys.feedback_key(self.key, goal_id),
            codec.encode(FeedbackMessage(goal_id, feedback, seq), codec.WireFormat.MSGPACK),
            encoding=codec.zenoh_encoding(codec.WireFormat.MSGPACK),
        )

    def _publish_status(self, changed: list[_GoalRecord]) -> None:
        """Publish the status of the goals that just changed (not the whole history)."""
        with self._lock:
            entries = [GoalStatusEntry(g.goal_id, int(g.status)) for g in changed]
        self._status_pub.put(codec.encode(StatusMessage(entries), codec.WireFormat.MSGPACK))

    def status(self) -> StatusMessage:
        """Every goal kept (running ones and the results of the last
        :data:`RESULT_RETENTION` s): the answer to a query on ``status``, which a late
        subscriber asks as a transient-local ROS 2 topic would give it."""
        with self._lock:
            self._prune()
            return StatusMessage(
                [GoalStatusEntry(g.goal_id, int(g.status)) for g in self._goals.values()]
            )

    def _prune(self) -> None:
        """Forget results older than :data:`RESULT_RETENTION` (caller holds the lock)."""
        now = time.monotonic()
        while self._finished and now - self._finished[0].finished_at > RESULT_RETENTION:
            del self._goals[self._finished.popleft().goal_id]

    @property
    def busy(self) -> bool:
        """True while a goal is running."""
        with self._lock:
            return bool(self._active)

    def cancel_all(self) -> None:
        """Ask every running goal to stop (used at shutdown)."""
        self._cancel(GoalIdRequest(""))

    def close(self) -> None:
        """Cancel running goals and undeclare everything."""
        self.cancel_all()
        self._token.undeclare()
        self._clients.undeclare()
        for svc in self._services:
            svc.close()
        self._result_q.undeclare()
        self._status_pub.undeclare()


def _reply_error(query: zenoh.Query, fmt: codec.WireFormat, code: str, message: str) -> None:
    from schemas.errors import ErrorReply

    query.reply_err(
        codec.encode(ErrorReply(code, message), fmt), encoding=codec.zenoh_encoding(fmt)
    )


@dataclass
class GoalOutcome(Generic[Result]):
    """A finished goal: its status (:class:`GoalStatus`) and typed result."""

    goal_id: str
    status: GoalStatus
    result: Result
    feedback_count: int = 0  # feedback messages the server published for the goal


@dataclass
class _ResultQuery:
    """A get_result query in flight: its replies land in ``box``; ``done`` when it ends."""

    done: threading.Event
    box: list[Any]
    end: float  # when to stop waiting for it [s, monotonic]


class ClientGoal(Generic[Result]):
    """A goal sent by an :class:`ActionClient`: wait for its result or cancel it."""

    def __init__(
        self, client: ActionClient[Any, Result], goal_id: str, early: _ResultQuery | None = None
    ) -> None:
        self.goal_id = goal_id
        self._client = client
        self._early = early

    def result(
        self, timeout: float | None = None, interrupt: threading.Event | None = None
    ) -> GoalOutcome[Result]:
        """Block until the goal ends; ServerGoneError if the server dies, BusTimeoutError.

        If ``interrupt`` is set while waiting, :class:`GoalInterrupted` is raised and the goal
        keeps running (cancel it, then call ``result`` again).
        """
        early, self._early = self._early, None
        outcome = self._client._wait_result(self.goal_id, timeout, interrupt, early)
        # Feedback and result travel separate paths: let the goal's last feedback arrive first.
        self._client._await_feedback(self.goal_id, outcome.feedback_count, FEEDBACK_GRACE)
        self.close()
        return outcome

    def cancel(self) -> CancelReply:
        """Ask the server to cancel this goal."""
        return self._client.cancel(self.goal_id)

    def close(self) -> None:
        """Stop listening for feedback."""
        self._client._forget_feedback(self.goal_id)


class ActionClient(Generic[Goal, Result]):
    """Sends goals to an action server and waits for results, feedback and server death."""

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        result_type: Any = Any,
        feedback_type: Any = Any,
        *,
        fmt: codec.WireFormat = codec.WireFormat.MSGPACK,
        query_timeout: float = 10.0,
    ) -> None:
        self.key = key
        self._session = session
        self._result_type = result_type
        #: The get_result reply with its result decoded into ``result_type`` in one pass.
        self._reply_type: Any = _TypedResultReply[result_type]
        self._feedback_type = feedback_type
        self._fmt = fmt
        self._query_timeout = query_timeout
        self._send = ServiceClient[SendGoalReply](
            session, keys.action_key(key, keys.SEND_GOAL), SendGoalReply, fmt=fmt
        )
        self._cancel = ServiceClient[CancelReply](
            session, keys.action_key(key, keys.CANCEL_GOAL), CancelReply, fmt=fmt
        )
        # One feedback subscriber and one server-token subscriber per client, declared at its
        # first goal and kept: declaring them per goal cost more than the goal's round trips.
        self._lock = threading.Lock()
        self._feedback_arrived = threading.Condition(self._lock)
        self._feedback_sub: Any = None
        self._feedback_callbacks: dict[str, Callable[[Any], None]] = {}
        self._feedback_seen: dict[str, int] = {}
        self._token_sub: Any = None
        self._waiting: set[threading.Event] = set()
        self.client_id = uuid.uuid4().hex
        self._client_token: Any = None

    def close(self) -> None:
        """Undeclare the client's subscribers (the session's close does it too)."""
        with self._lock:
            subs = [self._feedback_sub, self._token_sub, self._client_token]
            self._feedback_sub = self._token_sub = self._client_token = None
        for sub in subs:
            if sub is not None:
                sub.undeclare()

    def _listen_feedback(self, goal_id: str, callback: Callable[[Any], None]) -> None:
        with self._lock:
            self._feedback_callbacks[goal_id] = callback
            if self._feedback_sub is None:
                self._feedback_sub = self._session.declare_subscriber(
                    keys.feedback_key(self.key, "**"), self._on_feedback
                )

    def _forget_feedback(self, goal_id: str) -> None:
        with self._lock:
            self._feedback_callbacks.pop(goal_id, None)
            self._feedback_seen.pop(goal_id, None)

    def _await_feedback(self, goal_id: str, count: int, timeout: float) -> None:
        """Wait (at most ``timeout`` [s]) until the goal's ``count`` feedback messages arrived."""
        deadline = time.monotonic() + timeout
        with self._feedback_arrived:
            while (
                goal_id in self._feedback_callbacks and self._feedback_seen.get(goal_id, 0) < count
            ):
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return  # lost on the way (Zenoh may drop publications under load)
                self._feedback_arrived.wait(remaining)

    def _on_feedback(self, sample: zenoh.Sample) -> None:
        goal_id = str(sample.key_expr).removeprefix(keys.feedback_key(self.key, ""))
        with self._lock:
            callback = self._feedback_callbacks.get(goal_id)
        if callback is None:
            return  # another client's goal, or one that already ended
        try:
            msg = codec.decode(
                sample.payload.to_bytes(), FeedbackMessage, codec.format_of(sample.encoding)
            )
            callback(msgspec.convert(msg.feedback, self._feedback_type))
        except (msgspec.MsgspecError, ValueError) as exc:
            log.warning("%s: bad feedback message: %s", self.key, exc)
        finally:
            with self._feedback_arrived:
                if goal_id in self._feedback_callbacks:
                    self._feedback_seen[goal_id] = self._feedback_seen.get(goal_id, 0) + 1
                self._feedback_arrived.notify_all()

    def _watch_server(self, gone: threading.Event) -> None:
        """Set ``gone`` when the server's liveliness token disappears (until :meth:`_unwatch`)."""
        with self._lock:
            self._waiting.add(gone)
            if self._token_sub is None:
                self._token_sub = self._session.liveliness().declare_subscriber(
                    keys.action_key(self.key, keys.SERVER), self._on_token
                )

    def _unwatch(self, gone: threading.Event) -> None:
        with self._lock:
            self._waiting.discard(gone)

    def _on_token(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            with self._lock:
                waiting = list(self._waiting)
            for gone in waiting:
                gone.set()

    def server_alive(self, timeout: float = 1.0) -> bool:
        """Whether the server's liveliness token is present."""
        replies = self._session.liveliness().get(
            keys.action_key(self.key, keys.SERVER), timeout=timeout
        )
        return any(r.ok is not None for r in replies)

    def send_goal(
        self,
        goal: Any,
        feedback: Callable[[Any], None] | None = None,
        goal_id: str | None = None,
        timeout: float | None = None,
    ) -> ClientGoal[Result]:
        """Send a goal (subscribing to its feedback first); GoalRejectedError if not accepted.

        ``timeout`` [s] bounds the wait for the acceptance (default :data:`ACCEPT_TIMEOUT`); the
        server refuses a goal that reaches it later (its deadline). The goal is cancelled by the
        server if this client's session goes away while it runs."""
        gid = goal_id or new_goal_id()
        wait = ACCEPT_TIMEOUT if timeout is None else timeout
        self._declare_client_token()
        if feedback is not None:
            self._listen_feedback(gid, feedback)
        try:
            # the goal Struct goes into the envelope as it is: encoded once, as the map
            # msgspec.to_builtins would have made of it
            request = SendGoalRequest(gid, goal, time.time() + wait, self.client_id)
            pending = self._send.request(request, timeout=wait)
            # Ask for the result right behind the goal, not after its acceptance: the server
            # sees the two in order and holds the second until the goal ends (one round trip
            # less; if it overtakes the goal, it answers unknown_goal and is asked again).
            early = self._send_result_query(gid, self._query_timeout)
            reply = pending.result()
        except BaseException:
            self._forget_feedback(gid)
            raise
        if not reply.accepted:
            self._forget_feedback(gid)
            raise GoalRejectedError(self.key, reply.reason)
        return ClientGoal(self, gid, early)

    def _declare_client_token(self) -> None:
        with self._lock:
            if self._client_token is None:
                self._client_token = self._session.liveliness().declare_token(
                    keys.action_key(self.key, f"{keys.CLIENT}/{self.client_id}")
                )

    def cancel(self, goal_id: str = "") -> CancelReply:
        """Cancel a goal (``""`` = every goal of the server)."""
        return self._cancel.call(GoalIdRequest(goal_id))

    def _wait_result(
        self,
        goal_id: str,
        timeout: float | None,
        interrupt: threading.Event | None = None,
        early: _ResultQuery | None = None,
    ) -> GoalOutcome[Result]:
        deadline = None if timeout is None else time.monotonic() + timeout
        gone = threading.Event()
        self._watch_server(gone)
        try:
            while True:
                if interrupt is not None and interrupt.is_set():
                    raise GoalInterrupted(self.key, goal_id)
                if gone.is_set():
                    raise ServerGoneError(self.key, goal_id)
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    raise BusTimeoutError(f"{self.key}: no result for goal {goal_id} in time")
                per_query = (
                    self._query_timeout
                    if remaining is None
                    else min(self._query_timeout, remaining)
                )
                if early is not None:
                    query, early = early, None
                    query.end = min(query.end, time.monotonic() + per_query + 0.5)
                    outcome = self._await_result(query, goal_id, gone, interrupt, early=True)
                else:
                    query = self._send_result_query(goal_id, per_query)
                    outcome = self._await_result(query, goal_id, gone, interrupt)
                if outcome is not None:
                    return outcome
        finally:
            self._unwatch(gone)

    def _send_result_query(self, goal_id: str, timeout: float) -> _ResultQuery:
        query = _ResultQuery(threading.Event(), [], time.monotonic() + timeout + 0.5)

        def on_reply(reply: zenoh.Reply) -> None:
            query.box.append(reply)
            query.done.set()

        # Called on Zenoh's own thread (indirect=False): the callback only keeps the reply and
        # sets an event. Zenoh's default starts a Python thread for every query's callback:
        # sending the query cost 97-102 us of CPU and 0.38-0.55 ms of wall clock, against 6 us.
        self._session.get(
            codec.key_expr(keys.action_key(self.key, keys.GET_RESULT)),
            zenoh.handlers.Callback(on_reply, query.done.set, indirect=False),
            payload=codec.encode(GoalIdRequest(goal_id), self._fmt),
            encoding=codec.zenoh_encoding(self._fmt),
            timeout=timeout,
        )
        return query

    def _await_result(
        self,
        query: _ResultQuery,
        goal_id: str,
        gone: threading.Event,
        interrupt: threading.Event | None,
        early: bool = False,
    ) -> GoalOutcome[Result] | None:
        """The outcome ``query`` brought, or None to ask again."""
        while not query.done.wait(0.002 if interrupt is not None else 0.05):
            if gone.is_set():
                raise ServerGoneError(self.key, goal_id)
            if interrupt is not None and interrupt.is_set():
                raise GoalInterrupted(self.key, goal_id)
            if time.monotonic() > query.end:
                return None
        if not query.box:  # no queryable answered: is the server still there?
            if not self.server_alive():
                raise ServerGoneError(self.key, goal_id)
            time.sleep(0.05)
            return None
        reply = query.box[0]
        if reply.ok is None:
            err = decode_error_reply(reply.err.payload.to_bytes(), reply.err.encoding)
            if err.code == ErrorCode.UNKNOWN_GOAL and not early:
                raise err
            return None  # Zenoh's own query timeout, or a query that overtook its goal
        data = codec.decode(
            reply.ok.payload.to_bytes(), self._reply_type, codec.format_of(reply.ok.encoding)
        )
        return GoalOutcome(data.goal_id, GoalStatus(data.status), data.result, data.feedback_count)

    def run(
        self,
        goal: Any,
        feedback: Callable[[Any], None] | None = None,
        timeout: float | None = None,
    ) -> GoalOutcome[Result]:
        """Send a goal and wait for its outcome."""
        return self.send_goal(goal, feedback).result(timeout)


__all__ = [
    "ActionClient",
    "ActionServer",
    "ClientGoal",
    "GoalHandle",
    "GoalOutcome",
    "NoServiceError",
    "new_goal_id",
]

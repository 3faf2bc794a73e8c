"""Exceptions of the bus runtime: one root, specific subclasses."""

from __future__ import annotations


class BusError(Exception):
    """Root of every error raised by :mod:`objectgrabber.bus`."""


class NoRouterError(BusError):
    """No Zenoh router answered at the configured endpoints."""

    def __init__(self, endpoints: list[str], detail: str = "") -> None:
        self.endpoints = endpoints
        msg = f"no Zenoh router answered at {', '.join(endpoints)}"
        if detail:
            msg += f" ({detail})"
        super().__init__(msg + "; start one with `grabber router` or `grabber up FLEET`")


class AccessDeniedError(NoRouterError):
    """Something accepts connections at the endpoints but refused the Zenoh session.

    Zenoh gives no reason (only the router's debug log has it): typically the router requires
    user/password or TLS credentials this client does not have, or they are wrong.
    """

    def __init__(self, endpoints: list[str], hint: str = "") -> None:
        self.endpoints = endpoints
        msg = (
            f"the Zenoh router at {', '.join(endpoints)} refused the connection: credentials "
            "may be missing or wrong"
        )
        if hint:
            msg += f" ({hint})"
        BusError.__init__(
            self, msg + "; set them in the file $GRABBER_ZENOH_CONFIG names (docs/security.md)"
        )


class ZenohRuntimeError(BusError):
    """Zenoh could not start its runtime because ``ZENOH_RUNTIME`` (Zenoh's own setting of its
    thread pools) does not parse; Zenoh panics on it at the first session."""

    def __init__(self, value: str, detail: str = "") -> None:
        self.value = value
        what = "is empty" if not value.strip() else "is not a Zenoh runtime configuration"
        msg = f"ZENOH_RUNTIME={value!r} {what}"
        if detail:
            msg += f" ({detail})"
        super().__init__(msg + "; unset it, or give one such as '(rx: (worker_threads: 2))'")


class NoServiceError(BusError):
    """Nothing answered a query on a key (no such service, or access denied by the router)."""

    def __init__(self, key: str) -> None:
        self.key = key
        super().__init__(
            f"nothing answered on {key!r}: no such service, or the router's access control "
            "denied the call (is the fleet up? `grabber list`)"
        )


class ServiceError(BusError):
    """A structured error ``{"code", "message"}``: raised by handlers, received by clients."""

    def __init__(self, code: str, message: str) -> None:
        self.code = code
        self.message = message
        super().__init__(f"{code}: {message}")


class ServerGoneError(BusError):
    """The action server disappeared (its liveliness token vanished) while a goal was running."""

    def __init__(self, action: str, goal_id: str) -> None:
        self.action = action
        self.goal_id = goal_id
        super().__init__(f"action server {action!r} is gone; goal {goal_id} has no result")


class GoalRejectedError(BusError):
    """The action server did not accept the goal (e.g. ``busy``)."""

    def __init__(self, action: str, reason: str) -> None:
        self.action = action
        self.reason = reason
        super().__init__(f"{action}: goal rejected ({reason})")


class BusTimeoutError(BusError):
    """A bounded wait ran out."""


class GoalInterrupted(BusError):
    """A wait for a goal's result was interrupted by the caller; the goal is still running."""

    def __init__(self, action: str, goal_id: str) -> None:
        self.action = action
        self.goal_id = goal_id
        super().__init__(f"stopped waiting for goal {goal_id} of {action!r}")

"""Errors of the supervisor and its commands; all derive from :class:`compose.fleet.FleetError`."""

from __future__ import annotations

from collections.abc import Sequence

from compose.fleet import FleetError


def _indented(lines: Sequence[str]) -> str:
    return "\n".join(f"    | {line}" for line in lines) if lines else "    | (no output)"


class SupervisorError(FleetError):
    """Root of everything the supervisor raises (itself a :class:`FleetError`)."""


class OverrideError(SupervisorError):
    """A ``--set SERVICE.OPTION=VALUE`` is malformed or names an unknown service."""


class FleetRunningError(SupervisorError):
    """The fleet name is already in use (a supervisor holds its lock, or its services are live)."""


class NotRunningError(SupervisorError):
    """No supervisor of that fleet is running (``grabber down``)."""


class RouterError(SupervisorError):
    """No router answers at the fleet's endpoint and the one we started did not come up."""


class ServiceStartError(SupervisorError):
    """A service did not become ready: it timed out or exited first."""

    def __init__(self, service: str, reason: str, last_lines: Sequence[str]) -> None:
        self.service = service
        self.reason = reason
        self.last_lines = list(last_lines)
        super().__init__(
            f"service {service!r} {reason}; its last log lines:\n{_indented(self.last_lines)}"
        )


class ReadinessTimeoutError(ServiceStartError):
    """A service's liveliness token did not appear within its ``ready_timeout``."""


class StopTimeoutError(SupervisorError):
    """A supervisor did not stop within the bound given to ``grabber down``."""


class ZygoteError(SupervisorError):
    """The zygote could not start, import its modules, or fork (it may have died)."""

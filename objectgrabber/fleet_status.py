"""Which services of which fleets are running, from their liveliness tokens."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import zenoh

from schemas import keys


def live_services(
    session: zenoh.Session, fleet: str | None = None, timeout: float = 2.0
) -> dict[str, dict[str, str]]:
    """``{fleet: {service: state}}`` for every liveliness token under ``grabber/``.

    The state is ``ready`` for a live token; a supervisor, where one runs, adds the services it
    manages that are not ready (starting, restarting, failed, stale).
    """
    pattern = f"{keys.fleet_prefix(fleet)}/**" if fleet else f"{keys.ROOT}/**"
    found: dict[str, dict[str, str]] = {}
    for reply in session.liveliness().get(pattern, timeout=timeout):
        if reply.ok is None:
            continue
        parts = str(reply.ok.key_expr).split("/")
        if len(parts) < 3 or any(p.startswith("_") for p in parts[2:]):
            continue
        found.setdefault(parts[1], {})["/".join(parts[2:])] = "ready"
    for fleet_name, states in supervisor_states(session, fleet, timeout).items():
        merged = found.setdefault(fleet_name, {})
        for name, state in states.items():
            if merged.get(name) != "ready" or state != "ready":
                merged[name] = state
    return {f: dict(sorted(s.items())) for f, s in sorted(found.items())}


def _supervisor_replies(
    session: zenoh.Session, fleet: str | None, timeout: float
) -> Iterator[dict[str, Any]]:
    """The decoded ``…/_supervisor/…/state`` replies of ``fleet``'s supervisors (every fleet's
    when None); undecodable ones are skipped."""
    import msgspec

    pattern = f"{keys.fleet_prefix(fleet) if fleet else keys.ROOT + '/*'}/_supervisor/**"
    replies = session.get(pattern, timeout=timeout, consolidation=zenoh.ConsolidationMode.NONE)
    for reply in replies:
        if reply.ok is None or not str(reply.ok.key_expr).endswith("/state"):
            continue
        try:
            data: Any = msgspec.json.decode(reply.ok.payload.to_bytes())
        except msgspec.DecodeError:
            continue
        if isinstance(data, dict):
            yield data


def supervisor_states(
    session: zenoh.Session, fleet: str | None = None, timeout: float = 2.0
) -> dict[str, dict[str, str]]:
    """Service states reported by running supervisors: ``grabber/<fleet>/_supervisor/state``,
    or ``_supervisor/<host>/state`` for each host part of a fleet that spans hosts (merged)."""
    states: dict[str, dict[str, str]] = {}
    for data in _supervisor_replies(session, fleet, timeout):
        try:
            name, part = str(data["fleet"]), {str(k): str(v) for k, v in data["services"].items()}
        except (KeyError, TypeError, AttributeError):
            continue
        states.setdefault(name, {}).update(part)
    return states


def started_with(
    session: zenoh.Session, fleet: str, timeout: float = 2.0
) -> tuple[str, str] | None:
    """The fleet file and world a running supervisor of ``fleet`` was started with (its
    state's ``file`` and ``world``), or None when no supervisor of that name answers."""
    for data in _supervisor_replies(session, fleet, timeout):
        if isinstance(data.get("file"), str):
            return str(data["file"]), str(data.get("world") or "")
    return None

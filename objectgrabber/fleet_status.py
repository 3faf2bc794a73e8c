"""Which services of which fleets are running, from their liveliness tokens."""

from __future__ import annotations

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


def supervisor_states(
    session: zenoh.Session, fleet: str | None = None, timeout: float = 2.0
) -> dict[str, dict[str, str]]:
    """Service states reported by running supervisors: ``grabber/<fleet>/_supervisor/state``,
    or ``_supervisor/<host>/state`` for each host part of a fleet that spans hosts (merged)."""
    import msgspec

    pattern = f"{keys.fleet_prefix(fleet) if fleet else keys.ROOT + '/*'}/_supervisor/**"
    states: dict[str, dict[str, str]] = {}
    replies = session.get(pattern, timeout=timeout, consolidation=zenoh.ConsolidationMode.NONE)
    for reply in replies:
        if reply.ok is None or not str(reply.ok.key_expr).endswith("/state"):
            continue
        try:
            data: Any = msgspec.json.decode(reply.ok.payload.to_bytes())
            part = {str(k): str(v) for k, v in data["services"].items()}
        except (msgspec.DecodeError, KeyError, TypeError, AttributeError):
            continue
        states.setdefault(str(data["fleet"]), {}).update(part)
    return states

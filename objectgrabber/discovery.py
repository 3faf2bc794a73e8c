"""What runs on the bus, from what the services declare: the ROS 2 graph (nodes, topics,
services, actions) of one fleet or of all.

Each service answers its :class:`~schemas.introspection.NodeInfo` on
``grabber/<fleet>/_node/<name>``; one wildcard query collects them all. Keys here are whole
(``grabber/ur10/joint_states``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import msgspec
import zenoh

from schemas import keys
from schemas.introspection import NodeInfo


@dataclass
class GraphEntry:
    """One key of the graph: its message type and the nodes on each side of it
    (``grabber/<fleet>/<service>``)."""

    key: str
    type: str = ""
    #: Publishers of a topic; servers of a service or an action.
    providers: list[str] = field(default_factory=list)
    #: Subscribers of a topic.
    users: list[str] = field(default_factory=list)


def node_infos(
    session: zenoh.Session, fleet: str | None = None, timeout: float = 2.0
) -> list[NodeInfo]:
    """Every running service's node info (of ``fleet``, or of every fleet), sorted by fleet
    and name; replies that do not decode are skipped."""
    infos: list[NodeInfo] = []
    replies = session.get(
        keys.node_info_pattern(fleet),
        timeout=timeout,
        consolidation=zenoh.ConsolidationMode.NONE,
    )
    for reply in replies:
        if reply.ok is None:
            continue
        try:
            infos.append(msgspec.json.decode(reply.ok.payload.to_bytes(), type=NodeInfo))
        except msgspec.MsgspecError:
            continue
    return sorted(infos, key=lambda i: (i.fleet, i.name))


def node_name(info: NodeInfo) -> str:
    """A node's whole name, ``grabber/<fleet>/<service>`` (its liveliness key)."""
    return keys.liveliness_key(info.fleet, info.name)


def _collect(
    infos: list[NodeInfo], kind: str, side: str, table: dict[str, GraphEntry]
) -> dict[str, GraphEntry]:
    for info in infos:
        for endpoint in getattr(info, kind):
            key = keys.service_key(info.fleet, endpoint.key)
            entry = table.setdefault(key, GraphEntry(key))
            entry.type = entry.type or endpoint.type
            getattr(entry, side).append(node_name(info))
    return table


def topics(infos: list[NodeInfo]) -> dict[str, GraphEntry]:
    """Every published or subscribed key with its publishers and subscribers."""
    table = _collect(infos, "publishers", "providers", {})
    return dict(sorted(_collect(infos, "subscribers", "users", table).items()))


def services(infos: list[NodeInfo]) -> dict[str, GraphEntry]:
    """Every served key with its servers (keys with wildcards, as ``params/**``, as declared)."""
    return dict(sorted(_collect(infos, "services", "providers", {}).items()))


def actions(infos: list[NodeInfo]) -> dict[str, GraphEntry]:
    """Every action with its servers."""
    return dict(sorted(_collect(infos, "actions", "providers", {}).items()))

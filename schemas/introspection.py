"""What a running service declares, for discovery (``grabber node|topic|service|action list``).

Every service process answers a query on ``grabber/<fleet>/_node/<name>`` (wildcards welcome:
``grabber/*/_node/*`` reaches every service of every fleet) with its :class:`NodeInfo`: the
keys it serves, publishes and subscribes to and their message types, as ``ros2 node info``
shows them.
"""

from __future__ import annotations

from typing import Any

import msgspec


class Endpoint(msgspec.Struct, frozen=True):
    """One key a service declares, relative to ``grabber/<fleet>/``, and its message type's
    name (``""`` when the service did not say)."""

    key: str
    type: str = ""


class NodeInfo(msgspec.Struct):
    """A running service: its name, fleet, and what it declares."""

    name: str
    fleet: str
    services: list[Endpoint] = []
    actions: list[Endpoint] = []
    publishers: list[Endpoint] = []
    subscribers: list[Endpoint] = []


def type_name(message_type: Any) -> str:
    """The name the CLI shows for a message type (``JointState``; ``""`` for Any)."""
    if message_type is Any or message_type is None:
        return ""
    return str(getattr(message_type, "__name__", message_type))

"""Every wire message by name, for ``grabber interface show NAME``."""

from __future__ import annotations

from typing import Any

import msgspec

from schemas import (
    action,
    camera,
    cart_move,
    coordinator,
    errors,
    frames,
    geometry,
    gripper,
    introspection,
    manip_query,
    object_finder,
    object_grabber,
    params,
    sim,
    trajectory,
    viewer,
)

_MODULES = (
    geometry,
    errors,
    action,
    params,
    frames,
    manip_query,
    gripper,
    introspection,
    trajectory,
    cart_move,
    object_grabber,
    object_finder,
    coordinator,
    sim,
    camera,
    object_finder,
    viewer,
)


def messages() -> dict[str, type[msgspec.Struct]]:
    """Message name → Struct type, for every Struct defined in :mod:`schemas`."""
    found: dict[str, type[msgspec.Struct]] = {}
    for module in _MODULES:
        for name, obj in vars(module).items():
            if (
                isinstance(obj, type)
                and issubclass(obj, msgspec.Struct)
                and obj.__module__ == module.__name__
            ):
                found[name] = obj
    return dict(sorted(found.items()))


def lookup(name: str) -> type[msgspec.Struct]:
    """A message by name (case-insensitive); KeyError listing the known names."""
    table = messages()
    for key, value in table.items():
        if key.lower() == name.lower():
            return value
    raise KeyError(f"unknown message {name!r}; known messages: {', '.join(table)}")


def schema(name: str) -> dict[str, Any]:
    """The JSON schema of a message."""
    return msgspec.json.schema(lookup(name))

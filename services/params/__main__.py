"""The parameter store: ``python -m services.params --fleet F``.

Values come from the fleet file's ``[params]`` table. ``params/<name>`` (no payload) reads one;
``params/<name>/set`` with ``{"value"}`` writes one (the type must match the current value's).
Parameters read once at start-up (the fleet file's ``read_only_params``, by default
``gripper_id``) are refused with ``read_only_param``; ``gripper_id`` must name a gripper of the
catalogue, or the service does not start. ``params`` alone answers every parameter
(``{"params": {name: value}}``).
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Sequence
from typing import Any

import msgspec

from compose.fleet import FleetError, FleetSpec
from objectgrabber.bus.errors import ServiceError
from objectgrabber.bus.node import Node
from robots.catalogue import load_gripper_catalogue
from schemas import keys
from schemas.codes import ErrorCode
from schemas.params import ParamSetRequest, ParamTable, ParamValueReply
from services.runtime import run_node


class ParamStore:
    """Named values of one fleet; thread-safe."""

    def __init__(self, values: dict[str, Any], read_only: Sequence[str] = ()) -> None:
        self._values = dict(values)
        self._read_only = frozenset(read_only)
        self._lock = threading.Lock()

    def names(self) -> list[str]:
        """The known parameter names."""
        with self._lock:
            return sorted(self._values)

    def table(self) -> dict[str, Any]:
        """Every parameter and its value."""
        with self._lock:
            return dict(sorted(self._values.items()))

    def get(self, name: str) -> Any:
        """The value of ``name``; ServiceError ``unknown_param`` listing the known names."""
        with self._lock:
            if name not in self._values:
                raise ServiceError(
                    ErrorCode.UNKNOWN_PARAM,
                    f"no parameter {name!r}; known parameters: {', '.join(sorted(self._values))}",
                )
            return self._values[name]

    def set(self, name: str, value: Any) -> Any:
        """Replace the value of a known, writable parameter with one of the same type."""
        current = self.get(name)
        if name in self._read_only:
            raise ServiceError(
                ErrorCode.READ_ONLY_PARAM,
                f"parameter {name!r} is read once at start-up and cannot change while the fleet "
                f"runs (it is {current!r}); change it in the fleet file and restart the fleet",
            )
        ok = isinstance(value, type(current)) or (
            isinstance(current, float) and isinstance(value, int) and not isinstance(value, bool)
        )
        if isinstance(current, int) and not isinstance(current, bool) and isinstance(value, bool):
            ok = False
        if not ok:
            raise ServiceError(
                ErrorCode.INVALID_REQUEST,
                f"parameter {name!r} holds a {type(current).__name__}; got a "
                f"{type(value).__name__} ({value!r})",
            )
        with self._lock:
            self._values[name] = value
        return value


def handle(store: ParamStore, prefix: str, key: str, request: Any) -> ParamValueReply | ParamTable:
    """Answer a query on ``<prefix>/<name>`` (read), ``<prefix>/<name>/set`` (write) or
    ``<prefix>`` (every parameter)."""
    rest = key[len(prefix) :].strip("/")
    if not rest:
        return ParamTable(store.table())
    parts = rest.split("/")
    if len(parts) == 1 and parts[0]:
        return ParamValueReply(parts[0], store.get(parts[0]))
    if len(parts) == 2 and parts[1] == keys.SET:
        req = msgspec.convert(request, ParamSetRequest)
        return ParamValueReply(parts[0], store.set(parts[0], req.value))
    raise ServiceError(
        ErrorCode.INVALID_REQUEST,
        f"expected params/<name> or params/<name>/set, got {rest!r}; "
        f"known parameters: {', '.join(store.names())}",
    )


def check_gripper_id(params: dict[str, Any]) -> None:
    """Raise :class:`compose.fleet.FleetError` unless ``gripper_id`` (when given) names a
    gripper of the catalogue."""
    if "gripper_id" not in params:
        return
    value = params["gripper_id"]
    grippers = load_gripper_catalogue()
    if isinstance(value, bool) or not isinstance(value, int) or value not in grippers:
        known = ", ".join(f"{g.id} {g.name}" for g in grippers.values())
        raise FleetError(f"params: gripper_id {value!r} is not a known gripper; known: {known}")


def setup(node: Node, fleet: FleetSpec, args: argparse.Namespace) -> None:
    """Serve the fleet's parameters."""
    check_gripper_id(fleet.params)
    store = ParamStore(fleet.params, fleet.read_only_params)
    prefix = node.key(keys.PARAMS)
    node.service(
        f"{keys.PARAMS}/**", Any, lambda key, req: handle(store, prefix, key, req), keyed=True
    )


def main() -> int:
    """Entry point."""
    return run_node(keys.PARAMS, setup, description=__doc__ or "")


if __name__ == "__main__":
    sys.exit(main())

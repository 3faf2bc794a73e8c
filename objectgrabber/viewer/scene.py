"""The drawn scene as meshcat commands: objects at paths, their poses and properties.

A path such as ``/objectgrabber/robot/tool0`` names a node of the browser's scene tree;
:meth:`Scene.set_transform` places a node in its parent (4×4 matrix, metres), and
:meth:`Scene.set_object` hangs an object on it. Each command is msgpack-encoded exactly as
meshcat's own Python client encodes it (msgpack) and handed to a sink (the web server).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

import msgspec
import numpy as np
from numpy.typing import NDArray

from objectgrabber.viewer.shapes import SceneObject

#: Command kinds the sink receives.
CommandKind = Literal["set_object", "set_transform", "set_property", "delete"]
#: A sink: (kind, path, msgpack bytes, property name or "").
Sink = Callable[[CommandKind, str, bytes, str], None]


_ENCODER = msgspec.msgpack.Encoder()


def _path(path: str) -> str:
    parts = [p for p in path.split("/") if p]
    return "/" + "/".join(parts)


class Scene:
    """Builds meshcat commands and hands them to a sink."""

    def __init__(self, sink: Sink) -> None:
        self._sink = sink

    def _send(self, kind: CommandKind, path: str, command: dict[str, Any], prop: str = "") -> int:
        data = _ENCODER.encode(command)
        self._sink(kind, path, data, prop)
        return len(data)

    def set_object(
        self, path: str, obj: SceneObject, pose: NDArray[np.float64] | None = None
    ) -> int:
        """Hang ``obj`` on node ``path``; ``pose`` (4×4) places the node in its parent.
        Returns the size of the object's message [bytes]."""
        path = _path(path)
        size = self._send("set_object", path, {"type": "set_object", "object": obj, "path": path})
        if pose is not None:
            self.set_transform(path, pose)
        return size

    def set_transform(self, path: str, matrix: NDArray[np.float64]) -> None:
        """Place node ``path`` in its parent by a 4×4 transform (translation in metres)."""
        path = _path(path)
        flat = [float(v) for v in np.asarray(matrix, dtype=float).T.flatten()]
        self._send("set_transform", path, {"type": "set_transform", "path": path, "matrix": flat})

    def set_property(self, path: str, name: str, value: Any) -> None:
        """Set a property (``visible``, ``position``, ``top_color``, ...) of node ``path``."""
        path = _path(path)
        command = {"type": "set_property", "path": path, "property": name, "value": value}
        self._send("set_property", path, command, name)

    def set_visible(self, path: str, visible: bool) -> None:
        """Show or hide node ``path`` and everything under it."""
        self.set_property(path, "visible", bool(visible))

    def delete(self, path: str) -> None:
        """Remove node ``path`` and everything under it."""
        path = _path(path)
        self._send("delete", path, {"type": "delete", "path": path})

"""A static frame tree with tf2's lookup meaning: ``lookup(target, source)`` = pose of source in
target. Frames marked ``moving`` hang off an arm link: they are known, but not connected to
``world`` by static transforms.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from objectgrabber import transforms as tf
from robots.spec import StaticFrame


class FrameTreeError(Exception):
    """Root of the frame tree's errors."""


class UnknownFrameError(FrameTreeError):
    """A frame name the tree does not know."""


class NotConnectedError(FrameTreeError):
    """Two known frames with no static chain between them."""


class FrameTree:
    """Static frames: each has a parent and its pose in the parent."""

    def __init__(self, frames: Iterable[StaticFrame], root: str = "world") -> None:
        self.root = root
        self._parent: dict[str, tuple[str, tf.Matrix]] = {}
        for frame in frames:
            self._parent[frame.name] = (frame.parent, tf.make(frame.xyz, frame.quaternion))
        self._known = {root, *self._parent, *(p for p, _ in self._parent.values())}

    def known(self) -> list[str]:
        """All frame names, sorted."""
        return sorted(self._known)

    def _chain(self, name: str) -> tuple[str, tf.Matrix]:
        """The top of ``name``'s chain and the pose of ``name`` in it."""
        if name not in self._known:
            raise UnknownFrameError(
                f"unknown frame {name!r}; known frames: {', '.join(self.known())}"
            )
        pose = np.eye(4)
        seen = {name}
        while name in self._parent:
            parent, t_parent_name = self._parent[name]
            pose = t_parent_name @ pose
            if parent in seen:
                raise FrameTreeError(f"frame cycle through {parent!r}")
            seen.add(parent)
            name = parent
        return name, pose

    def lookup(self, target: str, source: str) -> tf.Matrix:
        """The pose of ``source`` in ``target`` (4×4)."""
        top_t, t_top_target = self._chain(target)
        top_s, t_top_source = self._chain(source)
        if top_t != top_s:
            raise NotConnectedError(
                f"{source!r} (on {top_s!r}) and {target!r} (on {top_t!r}) are not connected by "
                "static transforms: frames on the moving side of the arm need the arm's joints "
                "(ask cart_move for the tool pose)"
            )
        return tf.inverse(t_top_target) @ t_top_source

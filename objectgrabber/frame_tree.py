"""A frame tree with tf2's lookup meaning: ``lookup(target, source)`` = pose of source in
target. Static frames come from the robot data; frames marked ``moving`` hang off an arm link,
which :class:`~robots.kinematics.LinkPoses` connects to the robot's root link from the
latest joint states (without it they are known but not connected to ``world``).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Protocol

import numpy as np

from objectgrabber import transforms as tf
from robots.spec import StaticFrame


class FrameTreeError(Exception):
    """Root of the frame tree's errors."""


class UnknownFrameError(FrameTreeError):
    """A frame name the tree does not know."""


class NotConnectedError(FrameTreeError):
    """Two known frames with no static chain between them."""


class MovingLinks(Protocol):
    """The robot's links at its current joints (:class:`robots.kinematics.LinkPoses`)."""

    links: list[str]

    def pose(self, link: str, anchor: str) -> tf.Matrix:
        """The pose of ``link`` in link ``anchor``."""
        ...


class FrameTree:
    """Static frames (each has a parent and its pose in the parent), and optionally the
    robot's links, each connected to the robot's root link by the current joints."""

    def __init__(
        self, frames: Iterable[StaticFrame], root: str = "world", links: MovingLinks | None = None
    ) -> None:
        self.root = root
        self._links = links
        self._parent: dict[str, tuple[str, tf.Matrix]] = {}
        for frame in frames:
            self._parent[frame.name] = (frame.parent, tf.make(frame.xyz, frame.quaternion))
        self._known = {root, *self._parent, *(p for p, _ in self._parent.values())}
        #: The robot link the static frames place (the UR10's base_link): the others hang
        #: off it through the joints.
        self._anchor = ""
        if links is not None:
            self._known.update(links.links)
            self._anchor = next((name for name in links.links if name in self._parent), "")

    def known(self) -> list[str]:
        """All frame names, sorted."""
        return sorted(self._known)

    def _chain(self, name: str, moving: bool) -> tuple[str, tf.Matrix]:
        """The top of ``name``'s chain and the pose of ``name`` in it (through the robot's
        joints too when ``moving``)."""
        if name not in self._known:
            raise UnknownFrameError(
                f"unknown frame {name!r}; known frames: {', '.join(self.known())}"
            )
        pose = np.eye(4)
        seen = {name}
        while name in self._parent or (moving and self._moves(name)):
            if name in self._parent:
                parent, t_parent_name = self._parent[name]
            else:
                assert self._links is not None
                parent, t_parent_name = self._anchor, self._links.pose(name, self._anchor)
            pose = t_parent_name @ pose
            if parent in seen:
                raise FrameTreeError(f"frame cycle through {parent!r}")
            seen.add(parent)
            name = parent
        return name, pose

    def _moves(self, name: str) -> bool:
        """Whether ``name`` is a robot link the joints connect to the anchor link."""
        return (
            self._links is not None
            and bool(self._anchor)
            and name not in (self._anchor, self.root)
            and name in self._links.links
        )

    def lookup(self, target: str, source: str) -> tf.Matrix:
        """The pose of ``source`` in ``target`` (4×4)."""
        top_t, t_top_target = self._chain(target, moving=False)
        top_s, t_top_source = self._chain(source, moving=False)
        if top_t != top_s and self._links is not None:  # static chains first: no joints needed
            top_t, t_top_target = self._chain(target, moving=True)
            top_s, t_top_source = self._chain(source, moving=True)
        if top_t != top_s:
            raise NotConnectedError(
                f"{source!r} (on {top_s!r}) and {target!r} (on {top_t!r}) are not connected by "
                "the frame tree"
            )
        return tf.inverse(t_top_target) @ t_top_source

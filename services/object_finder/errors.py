"""object_finder's exceptions: one root, :class:`FinderError`, one subclass per failure."""

from __future__ import annotations


class FinderError(Exception):
    """Root of every error object_finder raises."""


class FinderConfigError(FinderError):
    """``finder.toml`` is missing or malformed."""


class BlindCameraError(FinderError):
    """The depth image has (almost) no returns: the camera sees nothing within its range."""


class BadImageError(FinderError):
    """A depth image whose size or encoding does not match the camera's info."""

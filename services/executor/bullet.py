"""PyBullet plumbing: a quiet import and connection, and pose conversions.

PyBullet's C code prints a banner (stdout or stderr, depending on the build) and loader warnings
with ``printf`` on file descriptor 1. :func:`quiet_stdout` points fd 1 at a temporary file while
PyBullet runs such code, flushes the C library's buffer before restoring it and logs what was
caught at DEBUG level, so the process's stdout stays clean and nothing is lost. It acts on the
whole process: other threads that print to stdout meanwhile are caught too, which is why it is
used only while importing, connecting and loading.
"""

from __future__ import annotations

import ctypes
import functools
import logging
import os
import sys
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from functools import cache
from types import ModuleType
from typing import Any

from schemas.geometry import Point, Pose, Quaternion

_log = logging.getLogger(__name__)

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


@cache
def _libc() -> Any:
    return ctypes.CDLL(None)


@contextmanager
def quiet_stdout(also_stderr: bool = False) -> Iterator[None]:
    """Send what is written to fd 1 (and fd 2 if ``also_stderr``) inside the block to the log:
    DEBUG normally, WARNING when the block raises (the exception itself propagates)."""
    fds = (1, 2) if also_stderr else (1,)
    sys.stdout.flush()
    sys.stderr.flush()
    saved = {fd: os.dup(fd) for fd in fds}
    failed = False
    with tempfile.TemporaryFile(mode="w+b") as sink:
        for fd in fds:
            os.dup2(sink.fileno(), fd)
        try:
            yield
        except BaseException:
            failed = True
            raise
        finally:
            _libc().fflush(None)
            sys.stdout.flush()
            sys.stderr.flush()
            for fd, copy in saved.items():
                os.dup2(copy, fd)
                os.close(copy)
            sink.seek(0)
            caught = sink.read().decode(errors="replace").strip()
            if caught:
                _log.log(logging.WARNING if failed else logging.DEBUG, "pybullet: %s", caught)


@cache
def pybullet() -> ModuleType:
    """The ``pybullet`` module, imported without its build-time banner (stdout or stderr)."""
    with quiet_stdout(also_stderr=True):
        import pybullet as module
    return module


def connect(gui: bool = False) -> Any:
    """A new PyBullet client (a ``pybullet_utils.bullet_client.BulletClient``), DIRECT or GUI.

    BulletClient binds its client id to a PyBullet function on every attribute access (a
    ``functools.partial`` and an ``inspect`` check each time: ~2 µs, several times per physics
    step); this one keeps each bound function after its first use."""
    p = pybullet()
    with quiet_stdout():
        client_type = _caching_client_type()
        return client_type(connection_mode=p.GUI if gui else p.DIRECT)


@cache
def _caching_client_type() -> type:
    from pybullet_utils.bullet_client import BulletClient

    class CachingBulletClient(BulletClient):
        """A BulletClient that keeps the functions it bound to its client id."""

        def __getattr__(self, name: str) -> Any:
            attribute = super().__getattr__(name)
            if name != "disconnect" and isinstance(attribute, functools.partial):
                self.__dict__[name] = attribute  # found without __getattr__ from now on
            return attribute

        @property
        def client_id(self) -> int:
            """PyBullet's id of this client (for calls straight to the module: no bound
            function's keyword merge, ~0.7 µs a call for the per-step joint read)."""
            return int(self._client)

    return CachingBulletClient


def vec3(values: Sequence[float]) -> Vec3:
    """Three floats [m] as a tuple."""
    return (float(values[0]), float(values[1]), float(values[2]))


def quat(values: Sequence[float]) -> Quat:
    """A quaternion (x, y, z, w) as a tuple of floats."""
    return (float(values[0]), float(values[1]), float(values[2]), float(values[3]))


def to_bullet(pose: Pose) -> tuple[Vec3, Quat]:
    """A :class:`Pose` as PyBullet's (position [m], quaternion (x, y, z, w))."""
    p, q = pose.position, pose.orientation
    return (p.x, p.y, p.z), (q.x, q.y, q.z, q.w)


def from_bullet(position: Sequence[float], orientation: Sequence[float]) -> Pose:
    """PyBullet's (position [m], quaternion (x, y, z, w)) as a :class:`Pose`."""
    x, y, z, w = (float(c) for c in orientation)
    return Pose(
        position=Point(x=float(position[0]), y=float(position[1]), z=float(position[2])),
        orientation=Quaternion(x=x, y=y, z=z, w=w),
    )

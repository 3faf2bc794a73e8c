"""A live 3D view of a fleet in the browser (``grabber view FLEET``), drawn with meshcat.

See ``docs/viewer.md``. The pieces: :mod:`~objectgrabber.viewer.web_server` (loopback HTTP and
websocket server), :mod:`~objectgrabber.viewer.scene` (meshcat commands),
:mod:`~objectgrabber.viewer.robot_model` (URDF visuals, forward kinematics),
:mod:`~objectgrabber.viewer.world_model` (world-file shapes), :mod:`~objectgrabber.viewer.drawing`
(what goes where), :mod:`~objectgrabber.viewer.live` (bus inputs) and
:mod:`~objectgrabber.viewer.viewer` (the whole view).
"""

from __future__ import annotations

from objectgrabber.viewer.errors import (
    ViewerAssetError,
    ViewerBindError,
    ViewerError,
    ViewerModelError,
)

#: Default port of the viewer's web server on 127.0.0.1.
DEFAULT_PORT = 8070

__all__ = ["DEFAULT_PORT", "ViewerAssetError", "ViewerBindError", "ViewerError", "ViewerModelError"]

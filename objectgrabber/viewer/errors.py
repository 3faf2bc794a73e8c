"""Exceptions of the 3D viewer: one root, specific subclasses."""

from __future__ import annotations


class ViewerError(Exception):
    """Root of every error raised by :mod:`objectgrabber.viewer`."""


class ViewerBindError(ViewerError):
    """The web server could not listen on its loopback port (in use, or not allowed)."""

    def __init__(self, host: str, port: int, detail: str) -> None:
        self.host = host
        self.port = port
        super().__init__(
            f"cannot serve the viewer on http://{host}:{port} ({detail}); "
            "choose another port with --port"
        )


class ViewerModelError(ViewerError):
    """The robot, its URDF, the fleet file or the world file could not be loaded for drawing."""


class ViewerAssetError(ViewerError):
    """The bundled web client (meshcat's JavaScript viewer) is missing from the installation."""


class ViewerCameraError(ViewerError):
    """The point cloud could not be had: no depth camera answered, or its image is unusable."""

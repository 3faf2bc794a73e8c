"""Pictures of the world: TinyRenderer (headless, CPU) images encoded as PNG with Pillow.

The UR10's URDF has no materials, so PyBullet would draw it plain white; links whose URDF visuals
carry no ``<material>`` get the robot's ``render.link_color`` (:func:`colour_plain_links`).
"""

from __future__ import annotations

import io
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from services.executor.bullet import pybullet
from services.executor.errors import InvalidSnapshotError

#: Default camera: in front of the table, to the robot's right, looking at the work area [m].
DEFAULT_EYE = (2.0, -1.6, 1.6)
DEFAULT_TARGET = (0.55, 0.0, 0.8)
#: Vertical field of view [deg] and clipping planes [m].
FOV = 50.0
NEAR, FAR = 0.05, 20.0


def plain_links(urdf: Path) -> list[str]:
    """Names of the URDF links that have visuals but no material on any of them."""
    names = []
    for link in ET.parse(urdf).getroot().iter("link"):
        visuals = link.findall("visual")
        if visuals and all(v.find("material") is None for v in visuals):
            names.append(link.get("name", ""))
    return names


def colour_plain_links(
    client: Any, body: int, link_index: dict[str, int], urdf: Path, rgba: Sequence[float]
) -> int:
    """Give ``rgba`` to every link of ``body`` without URDF material; returns how many."""
    count = 0
    for name in plain_links(urdf):
        if name in link_index:
            client.changeVisualShape(body, link_index[name], rgbaColor=list(rgba))
            count += 1
    return count


def snapshot_png(
    client: Any, width: int, height: int, eye: Sequence[float] = (), target: Sequence[float] = ()
) -> bytes:
    """Render ``width`` × ``height`` px from ``eye`` toward ``target`` (world [m]) as PNG bytes.

    Empty ``eye`` / ``target`` take :data:`DEFAULT_EYE` / :data:`DEFAULT_TARGET`.
    """
    p = pybullet()
    eye3 = _vector(eye, DEFAULT_EYE, "eye")
    target3 = _vector(target, DEFAULT_TARGET, "target")
    if np.allclose(eye3, target3):
        raise InvalidSnapshotError(
            f"snapshot eye and target are both {eye3}; expected a camera "
            "position apart from the point it looks at"
        )
    view = client.computeViewMatrix(eye3, target3, [0.0, 0.0, 1.0])
    projection = client.computeProjectionMatrixFOV(FOV, width / height, NEAR, FAR)
    _, _, rgba, _, _ = client.getCameraImage(
        width,
        height,
        view,
        projection,
        renderer=p.ER_TINY_RENDERER,
        lightDirection=[1.0, -0.6, 2.0],
        shadow=1,
    )
    pixels = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3]
    buffer = io.BytesIO()
    Image.fromarray(pixels).save(buffer, format="PNG")
    return buffer.getvalue()


def _vector(values: Sequence[float], default: Sequence[float], what: str) -> list[float]:
    if not values:
        return list(default)
    if len(values) != 3:
        raise InvalidSnapshotError(
            f"snapshot {what} needs 3 values [x, y, z] m (or none for the default), "
            f"got {len(values)}"
        )
    return [float(v) for v in values]

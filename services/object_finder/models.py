"""Catalogue objects as geometric models resting on a surface: footprint, top-face height,
signed distance of points to the surface of the solid, and yaw folded by symmetry.

Coordinates are *surface coordinates*: x, y [m] in ``system_ref_frame`` and h [m] above the
support surface; an object rests with its own z up, its origin at h = height / 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robots.catalogue import BoxShape, CylinderShape, ObjectSpec

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Placement:
    """Where a model rests: centre x, y [m], yaw [rad] about the surface normal, and the height
    [m] of what it rests on above the surface (0: the surface; a stack: the object below's
    height)."""

    x: float
    y: float
    yaw: float
    base: float = 0.0


@dataclass(frozen=True)
class ObjectModel:
    """One catalogue object as a box or an upright cylinder."""

    spec: ObjectSpec

    @property
    def round(self) -> bool:
        """True for a cylinder: its yaw is not observable."""
        return isinstance(self.spec.shape, CylinderShape)

    @property
    def height(self) -> float:
        """Extent along the object's z: the top face's height above the surface [m]."""
        return 2.0 * self.spec.top

    @property
    def half_extents(self) -> Array:
        """Half the size along x, y, z [m] (a cylinder: its radius twice, half its height)."""
        shape = self.spec.shape
        if isinstance(shape, BoxShape):
            return np.array(shape.size, dtype=float) / 2.0
        return np.array([shape.radius, shape.radius, shape.height / 2.0])

    @property
    def footprint_area(self) -> float:
        """Area of the top face [m²]."""
        hx, hy, _ = self.half_extents
        return math.pi * hx * hx if self.round else 4.0 * hx * hy

    def describe(self) -> str:
        """``"a 0.2 × 0.035 × 0.035 box"`` or ``"a cylinder 0.066 across, 0.122 tall"``."""
        shape = self.spec.shape
        if isinstance(shape, BoxShape):
            return "a " + " × ".join(f"{s:g}" for s in shape.size) + " box"
        return f"a cylinder {shape.diameter:g} across, {shape.height:g} tall"

    @property
    def yaw_period(self) -> float:
        """The yaw turn [rad] after which the object looks the same (0: any, a round object)."""
        for symmetry in self.spec.effective_symmetries():
            if symmetry.axis == "z":
                return 0.0 if symmetry.fold == 0 else 2.0 * math.pi / symmetry.fold
        return 2.0 * math.pi

    def fold_yaw(self, yaw: float) -> float:
        """``yaw`` [rad] folded into [−period / 2, period / 2) (0 for a round object)."""
        period = self.yaw_period
        if period == 0.0:
            return 0.0
        return (yaw + period / 2.0) % period - period / 2.0

    def local(self, xyh: Array, placement: Placement) -> Array:
        """Points (x, y, h) in the object's frame at ``placement`` [m]."""
        c, s = math.cos(placement.yaw), math.sin(placement.yaw)
        dx = xyh[:, 0] - placement.x
        dy = xyh[:, 1] - placement.y
        h = xyh[:, 2] - placement.base - self.height / 2
        return np.column_stack([c * dx + s * dy, -s * dx + c * dy, h])

    def signed_distance(self, local: Array) -> Array:
        """Signed distance [m] of points in the object frame to its surface (< 0 inside)."""
        half = self.half_extents
        if self.round:
            q = np.column_stack(
                [np.hypot(local[:, 0], local[:, 1]) - half[0], np.abs(local[:, 2]) - half[2]]
            )
        else:
            q = np.abs(local) - half
        out = np.maximum(q, 0.0)
        outside = np.sqrt(np.einsum("ij,ij->i", out, out))
        return np.asarray(outside + np.minimum(q.max(axis=1), 0.0))

    def footprint_distance(self, local: Array) -> Array:
        """Signed distance [m] of points in the object frame to the footprint's outline in x, y
        (< 0 over the footprint)."""
        half = self.half_extents
        if self.round:
            return np.asarray(np.hypot(local[:, 0], local[:, 1]) - half[0])
        q = np.abs(local[:, :2]) - half[:2]
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        return np.asarray(outside + np.minimum(q.max(axis=1), 0.0))

    def inside_footprint(self, local: Array, grow: float = 0.0) -> NDArray[np.bool_]:
        """Which points lie over the footprint grown by ``grow`` [m] (negative: shrunk)."""
        half = self.half_extents
        if self.round:
            return np.asarray(np.hypot(local[:, 0], local[:, 1]) <= half[0] + grow)
        return np.asarray(
            (np.abs(local[:, 0]) <= half[0] + grow) & (np.abs(local[:, 1]) <= half[1] + grow)
        )

    def distance_gradient(self, local: Array) -> Array:
        """The gradient of :meth:`signed_distance` at points in the object frame, shape (n, 3)
        (unit vectors; a face's normal inside the solid)."""
        half = self.half_extents
        if self.round:
            radial = np.hypot(local[:, 0], local[:, 1])
            q = np.column_stack([radial - half[0], np.abs(local[:, 2]) - half[2]])
            sign = np.column_stack([np.ones(len(local)), np.sign(local[:, 2])])
        else:
            q = np.abs(local) - half
            sign = np.sign(local)
        g = _box_gradient(q, sign)
        if not self.round:
            return g
        unit = local[:, :2] / np.maximum(radial, 1e-12)[:, None]
        return np.column_stack([g[:, 0:1] * unit, g[:, 1]])

    def distance_and_gradient(self, local: Array) -> tuple[Array, Array]:
        """:meth:`signed_distance` and :meth:`distance_gradient` at once (a box's per-axis
        excess computed once: the 3D fit asks both at every step)."""
        if self.round:
            return self.signed_distance(local), self.distance_gradient(local)
        q = np.abs(local) - self.half_extents
        out = np.maximum(q, 0.0)
        norm = np.sqrt(np.einsum("ij,ij->i", out, out))
        distance = norm + np.minimum(q.max(axis=1), 0.0)
        outside = norm > 0.0
        g = out / np.where(outside, norm, 1.0)[:, None]  # inside, out is 0: the rows stay 0
        inner = np.flatnonzero(~outside)
        g[inner, np.argmax(q[inner], axis=1)] = 1.0
        g *= np.sign(local)
        return np.asarray(distance), g

    def footprint_gradient(self, local: Array) -> Array:
        """The gradient of :meth:`footprint_distance` in x, y, shape (n, 2)."""
        half = self.half_extents
        if self.round:
            radial = np.hypot(local[:, 0], local[:, 1])
            return np.asarray(local[:, :2] / np.maximum(radial, 1e-12)[:, None])
        return _box_gradient(np.abs(local[:, :2]) - half[:2], np.sign(local[:, :2]))


def _box_gradient(q: Array, sign: Array) -> Array:
    """The gradient of a box's signed distance from its per-axis excess ``q`` = |l| − half and
    the signs of l: outside, along the nearest point's offset; inside, the nearest face's normal."""
    out = np.maximum(q, 0.0)
    norm = np.sqrt(np.einsum("ij,ij->i", out, out))
    outside = norm > 0.0
    g = np.zeros_like(q)
    g[outside] = out[outside] / norm[outside, None]
    inner = ~outside
    nearest = np.argmax(q[inner], axis=1)
    g[np.flatnonzero(inner), nearest] = 1.0
    return np.asarray(g * sign)

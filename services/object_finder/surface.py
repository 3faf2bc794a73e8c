"""The support surface: the largest horizontal plane above the floor (or the one nearest a given
height), found in a height histogram, fitted by least squares, and its seen region (the convex
hull of the largest connected patch of its points, as a grid mask)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from services.object_finder.cloud import Points
from services.object_finder.clusters import clusters
from services.object_finder.config import SurfaceConfig

#: Grid cell of the surface's region [m].
REGION_CELL = 0.01
#: Most points the plane fit uses (a random sample of the candidates, seeded: a regular stride
#: can alias with the image's rows): 20 k points fit the plane to a few µm and keep the fit near
#: 10 ms.
FIT_SAMPLE = 20000


@dataclass
class Surface:
    """A horizontal plane z = a·x + b·y + c [m] and the region of it the camera sees."""

    coefficients: NDArray[np.float64]  # (a, b, c)
    centre: NDArray[np.float64]  # [x, y, z] of the seen region's middle [m]
    origin: NDArray[np.float64]  # x, y of the region mask's cell (0, 0) corner [m]
    mask: NDArray[np.bool_]  # region cells of REGION_CELL
    points: int

    @property
    def height(self) -> float:
        """Height at the centre [m]."""
        return float(self.centre[2])

    def heights(self, points: Points) -> NDArray[np.float64]:
        """Height of each point above the plane [m]."""
        a, b, c = self.coefficients
        # one matrix-vector product: a pass over the points, not one per coordinate
        return np.asarray(points @ np.array([-a, -b, 1.0]) - c)

    def over(self, xy: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Which points (x, y) [m] lie over the seen region."""
        u = (xy[:, 0] - self.origin[0]) / REGION_CELL
        v = (xy[:, 1] - self.origin[1]) / REGION_CELL
        rows, columns = self.mask.shape
        inside = (u >= 0.0) & (v >= 0.0) & (u < rows) & (v < columns)
        # non-negative: truncation is the floor
        flat = u[inside].astype(np.intp) * columns + v[inside].astype(np.intp)
        result = np.zeros(len(xy), dtype=bool)
        result[inside] = self.mask.ravel()[flat]
        return result


def candidate_heights(points: Points, config: SurfaceConfig) -> list[tuple[float, int]]:
    """Horizontal plane candidates: (height [m], point count), most points first."""
    z = points[:, 2]
    z = z[z > config.min_height]
    if z.size == 0:
        return []
    edges = np.arange(config.min_height, z.max() + 2 * config.bin, config.bin)
    counts, edges = np.histogram(z, edges)
    window = max(1, round(config.inlier / config.bin))
    counts = np.convolve(counts, np.ones(2 * window + 1, dtype=int), mode="same")
    peaks = [
        i
        for i in range(len(counts))
        if counts[i] >= config.min_points
        and counts[i] == counts[max(0, i - 2 * window) : i + 2 * window + 1].max()
    ]
    found = [(float((edges[i] + edges[i + 1]) / 2), int(counts[i])) for i in peaks]
    return sorted(found, key=lambda c: -c[1])


def _plane(points: Points) -> NDArray[np.float64]:
    """Least-squares (a, b, c) of z = a·x + b·y + c, centred for conditioning."""
    mean = points.mean(axis=0)
    d = points - mean
    normal = np.array(
        [[d[:, 0] @ d[:, 0], d[:, 0] @ d[:, 1]], [d[:, 0] @ d[:, 1], d[:, 1] @ d[:, 1]]]
    )
    a, b = np.linalg.solve(normal + 1e-12 * np.eye(2), [d[:, 0] @ d[:, 2], d[:, 1] @ d[:, 2]])
    return np.array([a, b, mean[2] - a * mean[0] - b * mean[1]])


def fit_surface(points: Points, height: float, config: SurfaceConfig) -> Surface | None:
    """The plane near ``height`` [m], refined by least squares over its largest connected patch;
    None when it is not horizontal or has too few points."""
    near = points[np.abs(points[:, 2] - height) < 2 * config.inlier]
    if len(near) < config.min_points:
        return None
    if len(near) > FIT_SAMPLE:
        keep = np.random.default_rng(0).random(len(near)) < FIT_SAMPLE / len(near)
        scale = len(near) / max(int(keep.sum()), 1)
        near = near[keep]
    else:
        scale = 1.0
    patch = clusters(near[:, :2], REGION_CELL, round(config.min_points / scale))
    if not patch:
        return None
    inliers = near[patch[0]]
    coefficients = np.array([0.0, 0.0, height])
    for _ in range(3):
        coefficients = _plane(inliers)
        residual = inliers[:, 2] - inliers[:, :2] @ coefficients[:2] - coefficients[2]
        inliers = inliers[np.abs(residual) < config.inlier]
        if len(inliers) * scale < config.min_points:
            return None
    tilt = math.degrees(math.atan(math.hypot(coefficients[0], coefficients[1])))
    if tilt > config.max_tilt:
        return None
    region = _region(inliers[:, :2])
    if region is None:
        return None
    origin, mask = region
    low, high = inliers[:, :2].min(axis=0), inliers[:, :2].max(axis=0)
    middle = (low + high) / 2
    centre = np.array([*middle, middle @ coefficients[:2] + coefficients[2]])
    return Surface(coefficients, centre, origin, mask, round(len(inliers) * scale))


def _region(
    xy: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.bool_]] | None:
    """The convex hull of ``xy`` [m] as a mask of REGION_CELL cells, and its corner; None when
    the cells lie on a line (no area: not a surface)."""
    from scipy.spatial import ConvexHull, Delaunay, QhullError  # at first use (clusters.WARM_UP)

    origin = xy.min(axis=0)
    shape = np.floor((xy.max(axis=0) - origin) / REGION_CELL).astype(int) + 1
    index = np.floor((xy - origin) / REGION_CELL).astype(int)
    grid = np.zeros(shape, dtype=bool)
    grid[index[:, 0], index[:, 1]] = True
    occupied = np.argwhere(grid)
    try:
        hull = Delaunay(occupied[ConvexHull(occupied).vertices].astype(float))
    except QhullError:
        return None
    u, v = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    cells = np.column_stack([u.ravel(), v.ravel()]).astype(float)
    mask = (hull.find_simplex(cells) >= 0).reshape(shape)
    return origin, mask


def find_surface(
    points: Points, config: SurfaceConfig, near_height: float | None = None
) -> Surface | None:
    """The largest horizontal plane above the floor, or the one nearest ``near_height`` [m]."""
    candidates = candidate_heights(points, config)
    if near_height is not None:
        candidates.sort(key=lambda c: abs(c[0] - near_height))
    for height, _ in candidates:
        surface = fit_surface(points, height, config)
        if surface is not None:
            return surface
    return None

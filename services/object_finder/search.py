"""Template search: where a model's top face best covers the points seen at its height.

Per candidate yaw the top-layer points are turned into the model's axes and binned into an
occupancy grid; a box filter the size of the footprint counts the occupied cells under every
placement, and a larger one the occupied cells in the ring around it. The score is the covered
fraction minus ``border_weight`` times the ring's occupied fraction, so that of two touching
objects the placement flush with the outer edges wins over one straddling the seam.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from services.object_finder.config import MatchConfig
from services.object_finder.models import Array, ObjectModel, Placement


@dataclass(frozen=True)
class Candidate:
    """A placement found by the search and the fraction of its footprint covered (0–1)."""

    placement: Placement
    coverage: float
    score: float


def _disk(radius_cells: float) -> NDArray[np.float64]:
    r = math.ceil(radius_cells)
    u, v = np.mgrid[-r : r + 1, -r : r + 1]
    return (u * u + v * v <= radius_cells * radius_cells).astype(float)


def _grid(points: Array, cell: float, pad: float) -> tuple[NDArray[np.float64], Array]:
    """Occupancy of ``points`` (x, y) [m] in cells of ``cell`` [m], ``pad`` [m] around; returns
    the grid and the centre of cell (0, 0)."""
    low = points.min(axis=0) - pad
    size = np.ceil((points.max(axis=0) + pad - low) / cell).astype(int) + 1
    index = np.floor((points - low) / cell).astype(int)
    grid = np.zeros(size, dtype=float)
    grid[index[:, 0], index[:, 1]] = 1.0
    return grid, low + cell / 2.0


def best_placement(
    model: ObjectModel, top: Array, cell: float, config: MatchConfig
) -> Candidate | None:
    """The best-scoring placement of ``model`` over the top-layer points ``top`` (x, y) [m]."""
    if len(top) == 0:
        return None
    half = model.half_extents
    pad = float(np.hypot(half[0], half[1])) + config.border + cell
    ring = config.border / cell
    best: Candidate | None = None
    if model.round:
        yaws = [0.0]
    else:
        period = model.yaw_period or 2.0 * math.pi
        yaws = list(np.arange(0.0, period, math.radians(config.yaw_step)))
    for yaw in yaws:
        c, s = math.cos(yaw), math.sin(yaw)
        turned = np.column_stack([c * top[:, 0] + s * top[:, 1], -s * top[:, 0] + c * top[:, 1]])
        grid, origin = _grid(turned, cell, pad)
        if model.round:
            inner = _disk(half[0] / cell)
            outer = _disk(half[0] / cell + ring)
            covered = ndimage.correlate(grid, inner, mode="constant")
            around = ndimage.correlate(grid, outer, mode="constant") - covered
            area, ring_area = inner.sum(), outer.sum() - inner.sum()
        else:
            size = (max(1, round(2 * half[0] / cell)), max(1, round(2 * half[1] / cell)))
            big = (size[0] + 2 * round(ring), size[1] + 2 * round(ring))
            area, ring_area = size[0] * size[1], big[0] * big[1] - size[0] * size[1]
            covered = ndimage.uniform_filter(grid, size, mode="constant") * area
            around = ndimage.uniform_filter(grid, big, mode="constant") * (big[0] * big[1])
            around -= covered
        score = covered / area - config.border_weight * around / max(ring_area, 1.0)
        i, j = np.unravel_index(int(np.argmax(score)), score.shape)
        if best is not None and score[i, j] <= best.score:
            continue
        u, v = origin + cell * np.array([i, j], dtype=float)
        if not model.round:  # an even window's centre is half a cell before its index
            u -= cell / 2 if size[0] % 2 == 0 else 0.0
            v -= cell / 2 if size[1] % 2 == 0 else 0.0
        x, y = c * u - s * v, s * u + c * v
        coverage = float(covered[i, j] / area)
        best = Candidate(Placement(float(x), float(y), float(yaw)), coverage, float(score[i, j]))
    return best


def search(model: ObjectModel, top: Array, cell: float, config: MatchConfig) -> list[Candidate]:
    """Every placement of ``model`` over the top-layer points ``top`` (x, y) [m], greedily:
    take the best one covering at least ``min_coverage``, drop the points under it, repeat."""
    found: list[Candidate] = []
    remaining = top
    while len(found) < config.max_objects and len(remaining) > 0:
        candidate = best_placement(model, remaining, cell, config)
        if candidate is None or candidate.coverage < config.min_coverage:
            break
        found.append(candidate)
        xyh = np.column_stack([remaining, np.full(len(remaining), model.height)])
        local = model.local(xyh, candidate.placement)
        remaining = remaining[~model.inside_footprint(local, config.border)]
    return found

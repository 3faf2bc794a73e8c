"""Connected groups of points in the surface's x, y (8-connected cells of a grid)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from services.object_finder.models import Array

#: scipy modules the finder imports at its first use, not with the service (~0.6 s of a
#: start's CPU): the service imports them in the background once it is ready
#: (``run_node(..., warm_up=...)``).
WARM_UP = ("scipy.ndimage", "scipy.spatial")


def clusters(xy: Array, cell: float, min_points: int = 1) -> list[NDArray[np.intp]]:
    """Indices of ``xy`` [m] per cluster (points in touching cells of ``cell`` [m]), largest
    first; clusters with fewer than ``min_points`` points are left out."""
    if len(xy) == 0:
        return []
    from scipy import ndimage  # at first use: see WARM_UP

    x, y = xy[:, 0], xy[:, 1]
    i = np.floor((x - x.min()) / cell).astype(np.intp)
    j = np.floor((y - y.min()) / cell).astype(np.intp)
    rows, columns = int(i.max()) + 1, int(j.max()) + 1
    flat = i * columns + j  # one flat index, as in occupied()
    grid = np.zeros(rows * columns, dtype=bool)
    grid[flat] = True
    labels, count = ndimage.label(
        grid.reshape(rows, columns), structure=np.ones((3, 3), dtype=bool)
    )
    of_point = labels.ravel()[flat]
    order = np.argsort(of_point, kind="stable")
    bounds = np.searchsorted(of_point[order], np.arange(1, count + 2))
    groups = [order[bounds[k] : bounds[k + 1]] for k in range(count)]
    groups = [g for g in groups if len(g) >= min_points]
    return sorted(groups, key=len, reverse=True)


def occupied(xy: Array, cell: float) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
    """The grid of cells of ``cell`` [m] holding any of the points ``xy`` [m] (a mark per
    point, no sorting), and the index of its cell (0, 0)."""
    # a column at a time and one flat index: the reductions and the scatter over (n, 2) rows
    # cost ~10 × more
    i = np.floor(xy[:, 0] / cell).astype(np.int64)
    j = np.floor(xy[:, 1] / cell).astype(np.int64)
    low = np.array([i.min(), j.min()], dtype=np.int64)
    i -= low[0]
    j -= low[1]
    rows, columns = int(i.max()) + 1, int(j.max()) + 1
    grid = np.zeros(rows * columns, dtype=bool)
    grid[i * columns + j] = True
    return grid.reshape(rows, columns), low


def occupied_cells(xy: Array, cell: float) -> int:
    """How many cells of ``cell`` [m] the points ``xy`` [m] fall in."""
    if len(xy) == 0:
        return 0
    return int(occupied(xy, cell)[0].sum())

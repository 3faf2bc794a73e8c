"""Template search: where a model's top face best covers the points seen at its height.

Per candidate yaw the top-layer points are turned into the model's axes and binned into an
occupancy grid; a box filter the size of the footprint counts the occupied cells under every
placement, and a larger one the occupied cells in the ring around it. A third counts the cells
inside the footprint (less a cell at its edge) that the camera saw *through* at the top face's
height (a ray to something lower crossed it there): free space, which a resting object would
fill. The score is the covered fraction minus ``free_weight`` times the free fraction minus
``border_weight`` times the ring's occupied fraction: a placement straddling two touching
objects covers space seen through between them, a placement slid past a block's end covers
space seen through beyond it, and of two flush ones the placement flush with the outer edges
wins over one straddling the seam. Cells hidden from the camera (in a taller object's shadow)
are neither covered nor free: a placement's coverage is the covered fraction of its *visible*
cells, and at least ``min_area`` of its whole area must be covered.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from services.object_finder.clusters import occupied
from services.object_finder.config import MatchConfig
from services.object_finder.models import Array, ObjectModel, Placement


@dataclass(frozen=True)
class Candidate:
    """A placement found by the search and the fraction of its footprint's visible cells that
    its top face covers (0–1)."""

    placement: Placement
    coverage: float
    score: float
    #: the fraction of the footprint's area covered (0–1), hidden cells counting as empty
    area: float = 0.0


def _disk(radius_cells: float, width: int = 0) -> NDArray[np.float64]:
    """The cells within ``radius_cells`` of the centre of a square of ``width`` cells (odd; at
    least the disk's, the default)."""
    r = max(math.ceil(radius_cells), (width - 1) // 2)
    u, v = np.mgrid[-r : r + 1, -r : r + 1]
    return (u * u + v * v <= radius_cells * radius_cells).astype(float)


class _DiskSums:
    """Per cell of stacked grids (yaws, rows, columns), the sum of the cells under a centred
    symmetric kernel of ``width`` × ``width`` cells (odd), zeros outside: a correlation, by
    FFT (the disks' ~200 taps make ``ndimage.correlate`` ~10 × slower), rounded to the whole
    counts of 0/1 grids."""

    def __init__(self, grids: NDArray[np.floating], width: int) -> None:
        self.rows, self.columns = grids.shape[1], grids.shape[2]
        self.width = width
        self.padded = (self.rows + width - 1, self.columns + width - 1)
        self.spectrum = np.fft.rfft2(grids, self.padded, axes=(1, 2))

    def __call__(self, kernel: NDArray[np.float64]) -> NDArray[np.float64]:
        full = np.fft.irfft2(
            self.spectrum * np.fft.rfft2(kernel, self.padded), self.padded, axes=(1, 2)
        )
        r = self.width // 2
        return np.rint(full[:, r : r + self.rows, r : r + self.columns])


def cells(points: Array, cell: float) -> Array:
    """The centres of the cells of ``cell`` [m] that hold any of ``points`` (x, y) [m]."""
    if len(points) == 0:
        return points
    grid, low = occupied(points, cell)
    return np.asarray((np.argwhere(grid) + low + 0.5) * cell, dtype=np.float64)


def best_placement(
    model: ObjectModel,
    top: Array,
    free: Array,
    cell: float,
    config: MatchConfig,
    others: Array | None = None,
) -> Candidate | None:
    """The best-scoring placement of ``model`` over the top-layer points ``top`` (x, y) [m],
    with ``free`` (x, y) [m] the centres of the cells the camera saw through at the top face's
    height (:func:`cells`)."""
    found = placements(model, top, free, cell, config, others)
    return found[0] if found else None


def placements(
    model: ObjectModel,
    top: Array,
    free: Array,
    cell: float,
    config: MatchConfig,
    others: Array | None = None,
) -> list[Candidate]:
    """The best placement of each searched yaw, best score first (see :func:`best_placement`);
    ``others`` (x, y) [m]: where the camera saw something at or above the top face's height
    besides ``top`` (the top-layer points other placements took, what is higher).

    A sweep over the whole symmetry period is coarse to fine: every ``coarse_yaw_step``
    first, then the ``yaw_step`` yaws within a coarse step of the ``refine_best`` best."""
    others = top[:0] if others is None else others
    if len(top) == 0:
        return []
    half = model.half_extents
    pad = float(np.hypot(half[0], half[1])) + config.border + cell
    low, high = top.min(axis=0) - pad, top.max(axis=0) + pad
    free = np.compress(((free >= low) & (free <= high)).all(axis=1), free, axis=0)
    yaws, sweep = _yaws(model, top, cell, config)
    ratio = round(config.coarse_yaw_step / config.yaw_step)
    if not sweep or ratio < 2 or len(yaws) < 2 * ratio:
        return _sorted(_evaluate(model, top, free, others, yaws, cell, config))
    # every ratio-th yaw, then the yaws within ratio steps of the best few
    coarse = list(range(0, len(yaws), ratio))
    found: dict[int, Candidate | None] = {}
    for pick in (coarse, None):
        if pick is None:
            best = sorted(
                (k for k, c in found.items() if c is not None), key=lambda k: _by_score(found[k])
            )
            near = {
                (k + d) % len(yaws)
                for k in best[: config.refine_best]
                for d in range(1 - ratio, ratio)
            }
            pick = sorted(near - set(found))
        evaluated = _evaluate(model, top, free, others, [yaws[k] for k in pick], cell, config)
        found.update(zip(pick, evaluated, strict=True))
    return _sorted(list(found.values()))


def _sorted(found: list[Candidate | None]) -> list[Candidate]:
    """The candidates of ``found``, best score first."""
    return sorted((c for c in found if c is not None), key=_by_score)


def _by_score(candidate: Candidate | None) -> float:
    """Sort key: best score first, none last."""
    return -candidate.score if candidate is not None else math.inf


def _evaluate(
    model: ObjectModel,
    top: Array,
    free: Array,
    others: Array,
    yaw_list: list[float],
    cell: float,
    config: MatchConfig,
) -> list[Candidate | None]:
    """Per yaw of ``yaw_list`` [rad], the best placement of ``model`` over ``top`` (None where
    none covers ``min_area`` of the footprint): see :func:`placements`."""
    from scipy import ndimage  # at first use (clusters.WARM_UP)

    half = model.half_extents
    ring = config.border / cell
    # The turned grid reaches past the points by the footprint's half extent and its ring
    # along each of the model's axes: a placement centred farther out covers no point (the
    # filters count zeros outside the grid).
    reach = np.asarray(half[:2], dtype=float) + config.border + cell
    yaws = np.asarray(yaw_list, dtype=float)
    # every yaw at once: one grid per yaw stacked along the first axis (each as large as the
    # largest, its own cells first; the filters skip the yaw axis and count zeros outside)
    c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    u, v = c * top[:, 0] + s * top[:, 1], c * top[:, 1] - s * top[:, 0]
    low = np.stack([u.min(axis=1), v.min(axis=1)], axis=1) - reach
    high = np.stack([u.max(axis=1), v.max(axis=1)], axis=1) + reach
    sizes = np.ceil((high - low) / cell).astype(np.intp) + 1
    shape = (len(yaws), int(sizes[:, 0].max()), int(sizes[:, 1].max()))
    origins = low + cell / 2.0
    grid = _occupancy(top, c, s, origins, sizes, shape, cell)
    through = _occupancy(free, c, s, origins, sizes, shape, cell)
    # the top-layer points, and what else the camera saw at or above the top face's height
    visible = np.maximum(through, grid)
    if len(others):
        np.maximum(visible, _occupancy(others, c, s, origins, sizes, shape, cell), out=visible)
    if model.round:
        outer = _disk(half[0] / cell + ring)
        inner = _disk(half[0] / cell, len(outer))
        core = _disk(max(half[0] / cell - 1.0, 0.5), len(outer))
        grid_sums = _DiskSums(grid, len(outer))
        covered = grid_sums(inner)
        known = _DiskSums(visible, len(outer))(inner)
        around = grid_sums(outer) - covered
        surface = _DiskSums(through, len(outer))(core)
        area, ring_area, core_area = inner.sum(), outer.sum() - inner.sum(), core.sum()
    else:
        size = (max(1, round(2 * half[0] / cell)), max(1, round(2 * half[1] / cell)))
        big = (size[0] + 2 * round(ring), size[1] + 2 * round(ring))
        small = (max(1, size[0] - 2), max(1, size[1] - 2))
        area, ring_area = size[0] * size[1], big[0] * big[1] - size[0] * size[1]
        core_area = small[0] * small[1]
        covered = ndimage.uniform_filter(grid, (1, *size), mode="constant") * area
        known = ndimage.uniform_filter(visible, (1, *size), mode="constant") * area
        around = ndimage.uniform_filter(grid, (1, *big), mode="constant") * (big[0] * big[1])
        around -= covered
        surface = ndimage.uniform_filter(through, (1, *small), mode="constant") * core_area
    score = (
        covered / area
        - config.free_weight * surface / core_area
        - config.border_weight * around / max(ring_area, 1.0)
    )
    # a yaw's cells beyond its own grid are none of its placements
    rows, columns = np.arange(shape[1]), np.arange(shape[2])
    beyond = (rows[None, :, None] >= sizes[:, 0, None, None]) | (
        columns[None, None, :] >= sizes[:, 1, None, None]
    )
    score[beyond] = -np.inf
    best = np.argmax(score.reshape(len(yaws), -1), axis=1)
    found: list[Candidate | None] = []
    for k, yaw in enumerate(yaws.tolist()):
        i, j = divmod(int(best[k]), shape[2])
        cu, cv = origins[k] + cell * np.array([i, j], dtype=float)
        if not model.round:  # an even window's centre is half a cell before its index
            cu -= cell / 2 if size[0] % 2 == 0 else 0.0
            cv -= cell / 2 if size[1] % 2 == 0 else 0.0
        cos, sin = math.cos(yaw), math.sin(yaw)
        x, y = cos * cu - sin * cv, sin * cu + cos * cv
        hit = float(covered[k, i, j])
        if hit < config.min_area * area:
            found.append(None)
            continue
        # of the footprint's cells the camera could see (a top face or the camera's view
        # through its height), the fraction covered: what a taller object's shadow hides
        # lowers neither
        coverage = float(hit / max(float(known[k, i, j]), 1.0))
        placement = Placement(float(x), float(y), float(yaw))
        found.append(Candidate(placement, coverage, float(score[k, i, j]), hit / area))
    return found


#: A cluster whose top covers at most this many times the footprint's area is one object: its
#: principal axis gives the yaw, and only a few steps around it are searched.
SINGLE_AREA = 1.3
#: Search steps on each side of the principal axis for a single object.
AXIS_STEPS = 2


def _yaws(
    model: ObjectModel, top: Array, cell: float, config: MatchConfig
) -> tuple[list[float], bool]:
    """The yaws [rad] to search: one for a round model; a few around the principal axis of the
    points of a single elongated object; else every ``yaw_step`` over the symmetry's period
    (a sweep: then True)."""
    if model.round:
        return [0.0], False
    step = math.radians(config.yaw_step)
    half = model.half_extents
    elongated = half[0] > 1.5 * half[1] or half[1] > 1.5 * half[0]
    area = occupied(top, cell)[0].sum() * cell * cell
    if elongated and area <= SINGLE_AREA * model.footprint_area and len(top) >= 3:
        centred = top - top.mean(axis=0)
        axis = np.linalg.svd(centred, full_matrices=False)[2][0]
        along = math.atan2(axis[1], axis[0]) - (0.0 if half[0] >= half[1] else math.pi / 2)
        return [along + k * step for k in range(-AXIS_STEPS, AXIS_STEPS + 1)], False
    period = model.yaw_period or 2.0 * math.pi
    return [float(y) for y in np.arange(0.0, period, step)], True


def _occupancy(
    points: Array,
    c: Array,
    s: Array,
    origins: Array,
    sizes: NDArray[np.intp],
    shape: tuple[int, int, int],
    cell: float,
) -> NDArray[np.float32]:
    """Occupancy grids of ``shape`` (yaws, rows, columns), one per yaw, of ``points`` (x, y)
    [m] turned by each yaw (cosines ``c``, sines ``s``, shape (yaws, 1)): yaw k's cell (0, 0)
    is centred at ``origins[k]``, its grid is ``sizes[k]`` cells and the points beyond it are
    left out."""
    # float32: the filters' passes over the stacked grids ~1.5 × faster; their sums are whole
    # counts of a few hundred cells, exact to ~1e-5 in float32
    grid = np.zeros(shape[0] * shape[1] * shape[2], dtype=np.float32)
    if len(points):
        x, y = points[:, 0], points[:, 1]
        # the cell of (c·x + s·y − origin) / cell, rounded: scaled once, not per point
        c, s, offset = c / cell, s / cell, 0.5 - origins / cell
        i = np.floor(c * x + s * y + offset[:, 0:1]).astype(np.intp)
        j = np.floor(c * y - s * x + offset[:, 1:2]).astype(np.intp)
        # one unsigned comparison a side: a negative index is a huge one
        rows, columns = sizes[:, 0:1].astype(np.uintp), sizes[:, 1:2].astype(np.uintp)
        keep = (i.astype(np.uintp) < rows) & (j.astype(np.uintp) < columns)
        flat = (np.arange(shape[0])[:, None] * shape[1] + i) * shape[2] + j
        grid[flat[keep]] = 1.0
    return grid.reshape(shape)


#: A cluster whose cells cover less than this fraction of ``min_area`` of the footprint is not
#: searched: a placement's covered cells, counted in a grid turned to its yaw, cannot reach
#: ``min_area`` (the turned grid counts a cluster's cells within a factor ~1.5 of the
#: axis-aligned one; 0.5 leaves room).
HOPELESS = 0.5

#: How many distinct first placements a cluster of several objects tries.
ALTERNATIVES = 3
#: A sequence of placements each covering at least this fraction of its footprint's area that
#: leaves too few points for another explains the cluster: no further first placement is tried.
COMPLETE = 0.85
#: First placements closer than this in position [m] and yaw [rad] are the same one.
DISTINCT = (0.015, math.radians(12.0))


def search(
    model: ObjectModel,
    top: Array,
    free: Array,
    cell: float,
    config: MatchConfig,
    above: Array | None = None,
) -> list[Candidate]:
    """Every placement of ``model`` over the top-layer points ``top`` (x, y) [m]: take the best
    one covering at least ``min_coverage`` of its visible cells, drop the points under it,
    repeat. A cluster larger than one object tries the :data:`ALTERNATIVES` best distinct first
    placements and keeps the sequence whose placements cover the most area (a first placement
    straddling two touching objects takes both's points and leaves the second unfound).
    ``free`` (x, y) [m]: the centres of the cells the camera saw through at the top face's
    height. ``above`` (x, y) [m]: where something higher than the top face was seen (another
    object on it, an arm over it); those cells are visible and not covered, so an object
    hidden under another one is not reported (a shadow, with no points, hides nothing).
    """
    area = occupied(top, cell)[0].sum() * cell * cell
    if _hopeless(model, area, config):
        return []
    others = top[:0] if above is None else above
    firsts = placements(model, top, free, cell, config, others)
    firsts = [c for c in firsts if c.coverage >= config.min_coverage]
    if not firsts:
        return []
    if area <= SINGLE_AREA * model.footprint_area:
        return _greedy(model, top, free, cell, config, firsts[0], others)[0]
    distinct: list[Candidate] = []
    for c in firsts:
        if all(not _same(model, c.placement, d.placement) for d in distinct):
            distinct.append(c)
        if len(distinct) == ALTERNATIVES:
            break
    runs = []
    for first in distinct:
        run, spent = _greedy(model, top, free, cell, config, first, others)
        runs.append(run)
        # every point taken by placements that each cover nearly all their footprint: no
        # other first placement explains the cluster better
        if spent and all(c.area >= COMPLETE for c in run):
            break
    return max(runs, key=lambda run: sum(c.area for c in run))


def _hopeless(model: ObjectModel, area: float, config: MatchConfig) -> bool:
    """Whether points whose cells cover ``area`` [m²] are too few for any placement of
    ``model`` to cover ``min_area`` of its footprint (a can's side at a block's height, say)."""
    return area < HOPELESS * config.min_area * model.footprint_area


def _same(model: ObjectModel, a: Placement, b: Placement) -> bool:
    period = model.yaw_period or 2.0 * math.pi
    turn = abs((a.yaw - b.yaw + period / 2) % period - period / 2)
    return math.hypot(a.x - b.x, a.y - b.y) < DISTINCT[0] and turn < DISTINCT[1]


def _greedy(
    model: ObjectModel,
    top: Array,
    free: Array,
    cell: float,
    config: MatchConfig,
    first: Candidate,
    others: Array,
) -> tuple[list[Candidate], bool]:
    """``first``, then greedily the best placement over the points no placement covers yet
    (``others``: what else is visible at the top face's height, see :func:`placements`; the
    points the placements took are too); and whether the points left are too few for another
    placement."""
    found: list[Candidate] = []
    remaining = top
    taken = [others]
    candidate: Candidate | None = first
    while candidate is not None and candidate.coverage >= config.min_coverage:
        found.append(candidate)
        xyh = np.column_stack([remaining, np.full(len(remaining), model.height)])
        local = model.local(xyh, candidate.placement)
        under = model.inside_footprint(local, config.border)
        taken.append(remaining[under])
        remaining = remaining[~under]
        if len(remaining) == 0:
            return found, True
        if len(found) >= config.max_objects:
            break
        if _hopeless(model, occupied(remaining, cell)[0].sum() * cell * cell, config):
            return found, True
        candidate = best_placement(model, remaining, free, cell, config, np.concatenate(taken))
    return found, False

"""Least-squares fit of a placed model to its points: the signed distance of every point to the
solid's surface, minimised over x, y and yaw (x, y for a round object) with a robust loss, within
``max_shift`` and ``max_turn`` of the template search's placement."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from services.object_finder.config import RefineConfig
from services.object_finder.models import Array, ObjectModel, Placement


def refine(
    model: ObjectModel,
    start: Placement,
    xyh: Array,
    config: RefineConfig,
    through: Array | None = None,
) -> tuple[Placement, float]:
    """The placement that best fits the points ``xyh`` (x, y, h) [m], and the RMS distance [m]
    of the points within ``margin`` of the fitted model (its fit error). ``through`` (x, y)
    [m]: where the camera saw through the top face's height; each such point inside the
    footprint adds its depth inside it as a residual (the footprint is pushed out of the space
    seen empty: what pins a block whose end face is hidden)."""
    empty = np.zeros((0, 2)) if through is None else through

    def placement(params: Array) -> Placement:
        yaw = start.yaw if model.round else float(params[2])
        return Placement(float(params[0]), float(params[1]), yaw, start.base)

    def distances(params: Array) -> Array:
        return model.signed_distance(model.local(xyh, placement(params)))

    x0 = np.array([start.x, start.y] if model.round else [start.x, start.y, start.yaw])
    # the search is good to a cell and a yaw step: a box whose ends are hidden (behind a taller
    # object, or in its own shadow) slides freely along its axis, which the search has pinned
    reach = np.array([config.max_shift, config.max_shift, math.radians(config.max_turn)])
    reach = reach[: len(x0)]
    if len(xyh) >= len(x0):
        terms = (_round_terms if model.round else _box_terms)(model, start, xyh, empty)
        best = placement(robust_fit(terms, x0, x0 - reach, x0 + reach, config.loss_scale))
    else:
        best = start
    distance = np.abs(distances(np.array([best.x, best.y, best.yaw])))
    close = distance[distance < config.margin]
    error = float(math.sqrt(np.mean(close**2))) if len(close) else math.inf
    return best, error


def _flat(
    model: ObjectModel, start: Placement, xyh: Array, through: Array
) -> tuple[int, Array, Array, Array, Array]:
    """What the flat forms share: how many points there are, the x and y [m] of the points and
    then of ``through``, and the points' excess height over the solid's half height [m] (which
    the placement does not change) with its positive part squared."""
    x = np.concatenate([xyh[:, 0], through[:, 0]])
    y = np.concatenate([xyh[:, 1], through[:, 1]])
    qz = np.abs(xyh[:, 2] - start.base - model.height / 2) - model.half_extents[2]
    return len(xyh), x, y, qz, np.maximum(qz, 0.0) ** 2


def _box_terms(
    model: ObjectModel, start: Placement, xyh: Array, through: Array
) -> Callable[[Array], tuple[Array, Array]]:
    """:func:`refine`'s residuals and Jacobian for a box (x, y, yaw), on flat arrays: the
    points' heights do not move with the placement, so each step turns x and y only (the same
    values as :meth:`ObjectModel.signed_distance` and the footprint's, ≈ 3 × less CPU than
    through :class:`ObjectModel`)."""
    hx, hy, _ = (float(v) for v in model.half_extents)
    n, x, y, qz, oz2 = _flat(model, start, xyh, through)

    def terms(params: Array) -> tuple[Array, Array]:
        c, s = math.cos(params[2]), math.sin(params[2])
        dx, dy = x - params[0], y - params[1]
        lx, ly = c * dx + s * dy, c * dy - s * dx
        qx, qy = np.abs(lx) - hx, np.abs(ly) - hy
        sx, sy = np.sign(lx), np.sign(ly)
        # the points: signed distance to the solid, its gradient (inside: the nearest face's)
        bx, by = qx[:n], qy[:n]
        ox, oy = np.maximum(bx, 0.0), np.maximum(by, 0.0)
        norm = np.sqrt(ox * ox + oy * oy + oz2)
        distance = norm + np.minimum(np.maximum(np.maximum(bx, by), qz), 0.0)
        outside = norm > 0.0
        safe = np.where(outside, norm, 1.0)
        on_x = (bx >= by) & (bx >= qz)
        on_y = ~on_x & (by >= qz)
        gx = np.where(outside, ox / safe, on_x) * sx[:n]
        gy = np.where(outside, oy / safe, on_y) * sy[:n]
        # the space seen through: depth inside the footprint, pushed out by its nearest edge
        fx, fy = qx[n:], qy[n:]
        inside = (fx < 0.0) & (fy < 0.0)
        depth = np.where(inside, -np.maximum(fx, fy), 0.0)
        along_x = fx >= fy
        gx = np.concatenate([gx, -sx[n:] * (inside & along_x)])
        gy = np.concatenate([gy, -sy[n:] * (inside & ~along_x)])
        # d local / d (x, y) is the turn's transpose, negated; d local / d yaw = (ly, −lx)
        jacobian = np.column_stack([-c * gx + s * gy, -s * gx - c * gy, gx * ly - gy * lx])
        return np.concatenate([distance, depth]), jacobian

    return terms


def _round_terms(
    model: ObjectModel, start: Placement, xyh: Array, through: Array
) -> Callable[[Array], tuple[Array, Array]]:
    """:func:`refine`'s residuals and Jacobian for an upright cylinder (x, y), on flat arrays:
    the distance depends on the points' offsets from the axis alone, so no turn (the same
    values as :meth:`ObjectModel.signed_distance` and the footprint's, ≈ 3 × less CPU than
    through :class:`ObjectModel`)."""
    radius = float(model.half_extents[0])
    n, x, y, qz, oz2 = _flat(model, start, xyh, through)

    def terms(params: Array) -> tuple[Array, Array]:
        dx, dy = x - params[0], y - params[1]
        radial = np.hypot(dx, dy)
        # d radial / d (x, y) of the placement is −(dx, dy) / radial
        ux, uy = dx / np.maximum(radial, 1e-12), dy / np.maximum(radial, 1e-12)
        # the points: signed distance to the solid, its radial slope (inside: 1 on the side)
        qr = radial[:n] - radius
        outer = np.maximum(qr, 0.0)
        norm = np.sqrt(outer * outer + oz2)
        distance = norm + np.minimum(np.maximum(qr, qz), 0.0)
        outside = norm > 0.0
        slope = np.where(outside, outer / np.where(outside, norm, 1.0), qr >= qz)
        # the space seen through: depth inside the footprint, pushed out radially
        inside = radial[n:] < radius
        depth = np.where(inside, radius - radial[n:], 0.0)
        rate = np.concatenate([-slope, inside.astype(float)])
        return np.concatenate([distance, depth]), np.column_stack([rate * ux, rate * uy])

    return terms


#: Iterations of :func:`robust_fit` at most.
MAX_ITERATIONS = 50
#: Its convergence: a step below this [m, rad] in every parameter (1 µm: three orders below
#: the pose errors the depth noise leaves).
STEP_TOLERANCE = 1e-6
#: Backtracking halvings of a step that raises the cost, at most.
HALVINGS = 6


def _soft_l1(residuals: Array, scale: float) -> float:
    """The soft-L1 cost Σ 2 s² (√(1 + (r / s)²) − 1) of ``residuals`` [m] at ``scale`` [m]."""
    z = (residuals / scale) ** 2
    return float(2.0 * scale**2 * np.sum(np.sqrt(1.0 + z) - 1.0))


def robust_fit(
    evaluate: Callable[[Array], tuple[Array, Array]],
    x0: Array,
    low: Array,
    high: Array,
    scale: float,
) -> Array:
    """The parameters within [``low``, ``high``] that minimise the soft-L1 cost (scale ``scale``
    [m]) of the residuals ``evaluate`` gives with their Jacobian: iteratively reweighted
    Gauss-Newton (weights 1 / √(1 + (r / s)²), the soft-L1 loss's derivative: the cost scipy's
    ``least_squares(loss="soft_l1")`` minimises), each step clipped to the bounds and halved
    while it raises the cost."""
    x = np.clip(x0, low, high)
    residuals, jacobian = evaluate(x)
    cost = _soft_l1(residuals, scale)
    damping = 1e-12 * np.eye(len(x))
    for _ in range(MAX_ITERATIONS):
        weights = 1.0 / np.sqrt(1.0 + (residuals / scale) ** 2)
        weighted = jacobian * weights[:, None]
        step = np.linalg.solve(weighted.T @ jacobian + damping, -(weighted.T @ residuals))
        for _ in range(HALVINGS + 1):
            trial = np.clip(x + step, low, high)
            trial_residuals, trial_jacobian = evaluate(trial)
            trial_cost = _soft_l1(trial_residuals, scale)
            if trial_cost <= cost:
                break
            step = step / 2.0
        else:
            return x  # no step lowers the cost: a minimum within the bounds
        moved = float(np.abs(trial - x).max())
        x, residuals, jacobian, cost = trial, trial_residuals, trial_jacobian, trial_cost
        if moved < STEP_TOLERANCE:
            break
    return x

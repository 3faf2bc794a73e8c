"""Least-squares fit of a placed model to its points: the signed distance of every point to the
solid's surface, minimised over x, y and yaw (x, y for a round object) with a robust loss, within
``max_shift`` and ``max_turn`` of the template search's placement."""

from __future__ import annotations

import math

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
    flat = np.column_stack([empty, np.full(len(empty), start.base + model.height / 2)])

    def placement(params: Array) -> Placement:
        yaw = start.yaw if model.round else float(params[2])
        return Placement(float(params[0]), float(params[1]), yaw, start.base)

    def distances(params: Array) -> Array:
        return model.signed_distance(model.local(xyh, placement(params)))

    def residuals(params: Array) -> Array:
        inside = np.maximum(-model.footprint_distance(model.local(flat, placement(params))), 0.0)
        return np.concatenate([distances(params), inside])

    def jacobian(params: Array) -> Array:
        # d local / d (x, y) is the turn's transpose, negated; d local / d yaw = (ly, −lx)
        yaw = placement(params).yaw
        c, s = math.cos(yaw), math.sin(yaw)
        local = model.local(xyh, placement(params))
        g = model.distance_gradient(local)
        rows = [
            -c * g[:, 0] + s * g[:, 1],
            -s * g[:, 0] - c * g[:, 1],
            g[:, 0] * local[:, 1] - g[:, 1] * local[:, 0],
        ]
        flat_local = model.local(flat, placement(params))
        active = model.footprint_distance(flat_local) < 0.0
        f = -model.footprint_gradient(flat_local) * active[:, None]
        flat_rows = [
            -c * f[:, 0] + s * f[:, 1],
            -s * f[:, 0] - c * f[:, 1],
            f[:, 0] * flat_local[:, 1] - f[:, 1] * flat_local[:, 0],
        ]
        n = len(params)
        return np.column_stack([np.concatenate([rows[k], flat_rows[k]]) for k in range(n)])

    x0 = np.array([start.x, start.y] if model.round else [start.x, start.y, start.yaw])
    scale = [0.01, 0.01] if model.round else [0.01, 0.01, 0.1]
    # the search is good to a cell and a yaw step: a box whose ends are hidden (behind a taller
    # object, or in its own shadow) slides freely along its axis, which the search has pinned
    reach = np.array([config.max_shift, config.max_shift, math.radians(config.max_turn)])
    reach = reach[: len(x0)]
    if len(xyh) >= len(x0):
        from scipy.optimize import least_squares  # at first use (clusters.WARM_UP)

        fit = least_squares(
            residuals,
            x0,
            jac=jacobian,
            loss="soft_l1",
            f_scale=config.loss_scale,
            x_scale=scale,
            max_nfev=50,
            bounds=(x0 - reach, x0 + reach),
        )
        best = placement(fit.x)
    else:
        best = start
    distance = np.abs(distances(np.array([best.x, best.y, best.yaw])))
    close = distance[distance < config.margin]
    error = float(math.sqrt(np.mean(close**2))) if len(close) else math.inf
    return best, error

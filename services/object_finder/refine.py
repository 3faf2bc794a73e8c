"""Least-squares fit of a placed model to its points: the signed distance of every point to the
solid's surface, minimised over x, y and yaw (x, y for a round object) with a robust loss."""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares

from services.object_finder.config import RefineConfig
from services.object_finder.models import Array, ObjectModel, Placement


def refine(
    model: ObjectModel, start: Placement, xyh: Array, config: RefineConfig
) -> tuple[Placement, float]:
    """The placement that best fits the points ``xyh`` (x, y, h) [m], and the RMS distance [m]
    of the points within ``margin`` of the fitted model (its fit error)."""

    def placement(params: Array) -> Placement:
        yaw = start.yaw if model.round else float(params[2])
        return Placement(float(params[0]), float(params[1]), yaw, start.base)

    def residuals(params: Array) -> Array:
        return model.signed_distance(model.local(xyh, placement(params)))

    x0 = [start.x, start.y] if model.round else [start.x, start.y, start.yaw]
    scale = [0.01, 0.01] if model.round else [0.01, 0.01, 0.1]
    if len(xyh) >= len(x0):
        fit = least_squares(
            residuals, x0, loss="soft_l1", f_scale=config.loss_scale, x_scale=scale, max_nfev=50
        )
        best = placement(fit.x)
    else:
        best = start
    distance = np.abs(residuals(np.array([best.x, best.y, best.yaw])))
    close = distance[distance < config.margin]
    error = float(math.sqrt(np.mean(close**2))) if len(close) else math.inf
    return best, error

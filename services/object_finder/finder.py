"""Find catalogue objects resting on the support surface in a point cloud.

1. The support surface: the largest horizontal plane above the floor (:mod:`.surface`).
2. What rests on it: points over the surface's seen region, between ``segment.min_height`` and
   ``segment.max_height`` above it, less the robot's (a ``robot`` mask: the self-filter of
   :mod:`.self_filter`, its links at the image's joint state). What is left of the robot, and
   what floats (a held object), shows the surface through its footprint and is refused.
3. Per catalogue object, the points at its top face's height are split into clusters and
   searched for placements of its top face (:mod:`.search`): on the surface, and on top of
   any catalogue object (a stack: the top face one object's height higher).
4. Every match is fitted to its model in 3D (:mod:`.refine`) with the points nearest to it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from objectgrabber import transforms as tf
from robots.catalogue import Catalogue, ObjectSpec
from schemas.codes import FindCode, ObjectId
from schemas.geometry import Header, Point, Pose, PoseStamped, Quaternion
from schemas.object_finder import FindReply, FoundObject
from services.object_finder.cloud import Points
from services.object_finder.clusters import clusters, occupied_cells
from services.object_finder.config import FinderConfig
from services.object_finder.models import Array, ObjectModel, Placement
from services.object_finder.refine import refine
from services.object_finder.search import cells, search
from services.object_finder.surface import Surface, find_surface

#: Which of some points (n, 3) [m] lie on the robot: a boolean mask (n,).
RobotMask = Callable[[Points], NDArray[np.bool_]]
#: Indices into an array.
Index = NDArray[np.intp]

#: How far inside its fitted footprint an object must show the surface to count as floating
#: [m]: beyond the side faces' lowest points (their lateral noise is ~1.7 mm at 1.15 m).
SEE_THROUGH_INSET = 0.008


@dataclass
class Match:
    """A catalogue object found on the surface."""

    model: ObjectModel
    placement: Placement
    coverage: float
    fit_error: float = 0.0
    #: where the camera saw through the top face's height near it, (x, y) [m]
    through: Array = field(default_factory=lambda: np.zeros((0, 2)))


@dataclass(frozen=True)
class _Kept:
    """The surface last fitted, for which view and ``surface_ht``, and how many points lay on
    it then."""

    key: tuple[tuple[float, ...], float | None]
    surface: Surface
    support: int


class ObjectFinder:
    """Finds the support surface and the catalogue's objects on it (robot-agnostic)."""

    def __init__(self, catalogue: Catalogue[ObjectSpec], config: FinderConfig) -> None:
        self.catalogue = catalogue
        self.config = config
        self.models = {oid: ObjectModel(spec) for oid, spec in catalogue.items()}
        #: The heights [m] an object may rest at: the surface, or on top of a catalogue object.
        self._bases = (0.0, *sorted({m.height for m in self.models.values()}))
        self._kept: _Kept | None = None
        #: How many resting points the last request's ``robot`` mask removed.
        self.robot_points = 0

    def recognises(self, object_id: int) -> bool:
        """Whether ``object_id`` is 0 (everything), TABLE_SURFACE or a catalogue object."""
        return object_id in (0, ObjectId.TABLE_SURFACE) or object_id in self.models

    def unrecognised(self, object_id: int) -> FindReply:
        """The reply for an id with no shape in the catalogue."""
        return FindReply(
            int(FindCode.OBJECT_CODE_NOT_RECOGNIZED),
            message=(
                f"object id {object_id} has no shape in the catalogue; known: "
                f"{self.catalogue.known()}, {int(ObjectId.TABLE_SURFACE)} TABLE_SURFACE, "
                "0 (every object)"
            ),
        )

    def find(
        self,
        points: Points,
        object_id: int,
        surface_ht: float | None = None,
        stamp: float = 0.0,
        eye: Array | None = None,
        view: tuple[float, ...] | None = None,
        robot: RobotMask | None = None,
    ) -> FindReply:
        """Answer an object_finder request from ``points`` [m] in ``system_ref_frame``, seen at
        ``stamp`` [s, simulated] by a camera at ``eye`` (x, y, z) [m] in the same frame (None:
        free space is only where the surface itself is seen). ``view``: what identifies the
        camera's view (:func:`.cloud.camera_key`); the surface is kept between requests of the
        same view (None: fitted on every request). ``robot``: which of the points it is given
        (n, 3) [m] lie on the robot (:class:`.self_filter.SelfFilter` at the image's joint
        state); they are left out of what rests on the surface (None: nothing is)."""
        if not self.recognises(object_id):
            return self.unrecognised(object_id)
        located = self._locate(points, surface_ht, view)
        if located is None:
            above = int(np.count_nonzero(points[:, 2] > self.config.surface.min_height))
            return FindReply(
                int(FindCode.OBJECT_NOT_FOUND),
                message=(
                    f"no horizontal surface of at least {self.config.surface.min_points} points "
                    f"above z {self.config.surface.min_height} m; the camera saw {len(points)} "
                    f"points, {above} of them above that height"
                ),
            )
        surface, xyh, index = located
        if robot is not None:
            xyh = self._without_robot(points, xyh, index, robot)
        height = surface.height
        if object_id == ObjectId.TABLE_SURFACE:
            x, y, z = (float(v) for v in surface.centre)
            return FindReply(
                int(FindCode.OBJECT_FOUND),
                object_pose=PoseStamped(Pose(Point(x, y, z), Quaternion()), self._header(stamp)),
                surface_ht=height,
                message=f"surface at z {height:.3f} m ({surface.points} points)",
            )
        wanted = list(self.models.values()) if object_id == 0 else [self.models[object_id]]
        viewpoint = None if eye is None else self._viewpoint(np.asarray(eye, float), surface)
        matches = self._match(wanted, xyh, viewpoint, (points, surface))
        found = [self._report(m, surface, stamp) for m in matches]
        if object_id == 0:
            found.sort(key=lambda f: (f.object_id, f.fit_error))
        else:
            found.sort(key=lambda f: f.fit_error)
        if not found:
            seen = clusters(
                xyh[xyh[:, 2] > self.config.segment.min_height, :2],
                self.config.segment.cell,
                self.config.segment.min_cluster_points,
            )
            what = "any catalogue object" if object_id == 0 else wanted[0].describe()
            return FindReply(
                int(FindCode.OBJECT_NOT_FOUND),
                surface_ht=height,
                message=(
                    f"{len(seen)} cluster{'s' if len(seen) != 1 else ''} on the surface at z "
                    f"{height:.3f}, none matches {what}"
                ),
            )
        names = ", ".join(self.catalogue[f.object_id].name for f in found)
        return FindReply(
            int(FindCode.OBJECT_FOUND),
            object_pose=found[0].object_pose,
            objects=found,
            surface_ht=height,
            message=f"found {len(found)} on the surface at z {height:.3f}: {names}",
        )

    def _resting_points(self, points: Points, surface: Surface) -> tuple[Array, Index, int]:
        """(x, y, h) of the points over the surface's region, from just below it to
        ``max_height`` above it; their indices in ``points``; and how many of them lie on it
        (within ``inlier``)."""
        h = surface.heights(points)
        band = h > -self.config.match.layer
        band &= h < self.config.segment.max_height
        index = np.flatnonzero(band)
        # np.take, np.compress: row gathers several times faster than indexing with an array
        # (or a mask) over ~10⁵ points
        xyh = np.take(points, index, axis=0)
        xyh[:, 2] = np.take(h, index)
        over = surface.over(xyh)
        xyh, index = np.compress(over, xyh, axis=0), np.compress(over, index)
        return xyh, index, int(np.count_nonzero(np.abs(xyh[:, 2]) < self.config.surface.inlier))

    def _locate(
        self, points: Points, surface_ht: float | None, view: tuple[float, ...] | None
    ) -> tuple[Surface, Array, Index] | None:
        """The support surface and the points resting on it (:meth:`_resting_points`). The
        surface fitted for the same ``view`` (the camera's pose and intrinsics) and
        ``surface_ht`` is kept while the points on it stay within ``surface.keep_tolerance`` of
        their number at its fit: a table that moved or changed height is fitted anew. Also the
        resting points' indices in ``points``."""
        kept = self._kept
        if view is not None and kept is not None and kept.key == (view, surface_ht):
            xyh, index, support = self._resting_points(points, kept.surface)
            if abs(support - kept.support) <= self.config.surface.keep_tolerance * kept.support:
                return kept.surface, xyh, index
        self._kept = None
        surface = find_surface(points, self.config.surface, surface_ht)
        if surface is None:
            return None
        xyh, index, support = self._resting_points(points, surface)
        if view is not None:
            self._kept = _Kept((view, surface_ht), surface, support)
        return surface, xyh, index

    def _without_robot(self, points: Points, xyh: Array, index: Index, robot: RobotMask) -> Array:
        """The resting points ``xyh`` less those on the robot: only the raised ones are asked
        (the surface's own points are not the robot's, and are most of them)."""
        raised = np.flatnonzero(xyh[:, 2] > self.config.segment.min_height)
        on_robot = raised[robot(points[index[raised]])]
        self.robot_points = len(on_robot)
        if len(on_robot) == 0:
            return xyh
        keep = np.ones(len(xyh), dtype=bool)
        keep[on_robot] = False
        return np.compress(keep, xyh, axis=0)

    @staticmethod
    def _viewpoint(eye: Array, surface: Surface) -> Array:
        """The camera's (x, y, h) [m] in surface coordinates."""
        return np.array([eye[0], eye[1], float(surface.heights(eye[None, :])[0])])

    def _free(
        self,
        xyh: Array,
        base: float,
        top: float,
        viewpoint: Array | None,
        box: tuple[Array, Array],
    ) -> Array:
        """Where the camera saw through the height ``top`` [m], (x, y) [m] within ``box`` (its
        low and high corners): every ray to a point lower than that crosses it on its way, so
        no top face can be there. Without a ``viewpoint``, where the level ``base`` [m] itself
        shows (which misses the edges hidden in an object's own shadow)."""
        layer = self.config.match.layer
        low, high = box
        if viewpoint is None:
            return _within(xyh[np.abs(xyh[:, 2] - base) < layer, :2], low, high)
        h = xyh[:, 2]
        # a ray to (x, y, h) crosses the height top at viewpoint + t·(point − viewpoint),
        # t = (eye − top) / (eye − h) growing with h: only points in the box scaled about the
        # viewpoint by 1 / t at both ends of h's range can land in the box
        eye, lowest, highest = viewpoint[2], min(float(h.min()), -layer), top - layer
        ends = [(eye - top) / (eye - lowest), (eye - top) / (eye - highest)]
        corners = [viewpoint[:2] + (c - viewpoint[:2]) / t for t in ends for c in (low, high)]
        reach_low, reach_high = np.min(corners, axis=0), np.max(corners, axis=0)
        x, y = xyh[:, 0], xyh[:, 1]
        keep = (h < highest) & (x >= reach_low[0]) & (x <= reach_high[0])
        keep &= (y >= reach_low[1]) & (y <= reach_high[1])
        below = np.compress(keep, xyh, axis=0)
        t = (eye - top) / (eye - below[:, 2])
        return _within(viewpoint[:2] + t[:, None] * (below[:, :2] - viewpoint[:2]), low, high)

    def _below(
        self,
        points: Points,
        surface: Surface,
        tops: list[tuple[float, tuple[Array, Array]]],
        viewpoint: Array,
    ) -> Array:
        """Of ``points``, those below the surface (the floor beyond the table's edges, its
        sides) as (x, y, h) [m] that :meth:`_free` may ask for any of ``tops`` (as
        :meth:`_nearby`): free space over the table's edges, where no point of the table itself
        lies beyond (a block's far end at the far edge)."""
        h = surface.heights(points)
        keep = h < -self.config.match.layer
        if not tops or not np.any(keep):
            return np.zeros((0, 3))
        low, high = self._reach(tops, viewpoint, float(h.min()))
        x, y = points[:, 0], points[:, 1]
        keep &= x >= low[0]
        keep &= x <= high[0]
        keep &= y >= low[1]
        keep &= y <= high[1]
        index = np.flatnonzero(keep)
        xyh = np.take(points, index, axis=0)
        xyh[:, 2] = np.take(h, index)
        return xyh

    def _match(
        self,
        models: list[ObjectModel],
        xyh: Array,
        viewpoint: Array | None = None,
        image: tuple[Points, Surface] | None = None,
    ) -> list[Match]:
        """The catalogue's ``models`` found in the resting points ``xyh`` (x, y, h) [m] seen
        from ``viewpoint``; ``image``: all the points and their surface, whose points below it
        show free space too (:meth:`_below`)."""
        seg, match_cfg = self.config.segment, self.config.match
        matches: list[Match] = []
        # the top layers and what is higher are all above the lowest top layer's bottom
        lowest = min([seg.min_height, *(m.height - match_cfg.layer for m in self.models.values())])
        raised = np.compress(xyh[:, 2] > lowest, xyh, axis=0)
        # each model's top layer at each base, its clusters and the box a placement over them
        # (or the fit's shift) can reach
        layers: list[tuple[float, ObjectModel, Array, list[Index], tuple[Array, Array]]] = []
        for base in self._bases:
            for model in models:
                layer = np.abs(raised[:, 2] - base - model.height) < match_cfg.layer
                top = raised[layer, :2]
                groups = clusters(top, 2 * seg.cell, seg.min_cluster_points)
                if not groups:
                    continue
                reach = float(np.hypot(*model.half_extents[:2])) + match_cfg.border + seg.cell
                reach += self.config.refine.max_shift
                box = (top.min(axis=0) - reach, top.max(axis=0) + reach)
                layers.append((base, model, top, groups, box))
        # the points any of them asks, in one pass over the surface's (most of the image)
        tops = [(base + model.height, box) for base, model, *_, box in layers]
        near = self._nearby(xyh, tops, viewpoint)
        if image is not None and viewpoint is not None:
            near = np.concatenate([near, self._below(*image, tops, viewpoint)])
        for base, model, top, groups, (low, high) in layers:
            # where a top face at this height would have hidden what the camera saw
            through = self._free(near, base, base + model.height, viewpoint, (low, high))
            free = cells(through, seg.cell)
            higher = raised[raised[:, 2] > base + model.height + match_cfg.layer, :2]
            above = cells(_within(higher, low, high), seg.cell)
            for group in groups:
                found = search(model, top[group], free, seg.cell, match_cfg, above)
                for candidate in found:
                    placement = replace(candidate.placement, base=base)
                    match = Match(model, placement, candidate.coverage)
                    match.through = self._near(match, through)
                    matches.append(match)
        fitted = self._fit(matches, raised[raised[:, 2] > seg.min_height])
        if not fitted:
            return []
        # the surface's own points near the matches (their footprints' reach beyond the fit)
        reach = max(float(np.hypot(*m.model.half_extents[:2])) for m in fitted)
        centres = np.array([[m.placement.x, m.placement.y] for m in fitted])
        close = _within(xyh, centres.min(axis=0) - reach, centres.max(axis=0) + reach)
        level = close[np.abs(close[:, 2]) < match_cfg.layer]
        return [m for m in fitted if not self._floating(m, level)]

    def _nearby(
        self, xyh: Array, tops: list[tuple[float, tuple[Array, Array]]], viewpoint: Array | None
    ) -> Array:
        """Of the points ``xyh`` (x, y, h) [m], those :meth:`_free` may ask for any of ``tops``:
        (the top face's height [m], the box of its low and high corners)."""
        if not tops:
            return xyh[:0]
        lowest = float(xyh[:, 2].min()) if len(xyh) else 0.0
        low, high = self._reach(tops, viewpoint, lowest)
        return _within(xyh, low, high)

    def _reach(
        self, tops: list[tuple[float, tuple[Array, Array]]], viewpoint: Array | None, lowest: float
    ) -> tuple[Array, Array]:
        """The low and high corners (x, y) [m] of where the points down to the height
        ``lowest`` [m] lie whose rays cross any of ``tops`` (the top face's height [m], the box
        of its corners)."""
        corners = [c for _, box in tops for c in box]
        if viewpoint is not None:
            # a ray from the camera to a point crosses a top face's height nearer the camera
            # than the point: the box scaled about the viewpoint (see _free)
            layer, eye = self.config.match.layer, viewpoint[2]
            lowest = min(lowest, -layer)
            scales = [(eye - h) / (eye - top) for top, _ in tops for h in (lowest, top - layer)]
            corners = [viewpoint[:2] + (c - viewpoint[:2]) * k for c in corners for k in scales]
        return np.min(corners, axis=0), np.max(corners, axis=0)

    def _near(self, match: Match, through: Array) -> Array:
        """Of the points ``through`` (x, y) [m] the camera saw through at the match's top face,
        those over its footprint grown by the fit's ``max_shift`` (where the fit may move it)."""
        local = match.model.local(
            np.column_stack([through, np.zeros(len(through))]), match.placement
        )
        return through[match.model.inside_footprint(local, self.config.refine.max_shift)]

    def _floating(self, match: Match, level: Array) -> bool:
        """Whether the surface shows through the match's footprint (it does not rest on it);
        ``level``: the points (x, y, h) [m] at the surface's height."""
        model, cell = match.model, self.config.segment.cell
        p, reach = match.placement, float(np.hypot(*match.model.half_extents[:2]))
        level = _within(
            level, np.array([p.x - reach, p.y - reach]), np.array([p.x + reach, p.y + reach])
        )
        local = model.local(level, match.placement)
        under = level[model.inside_footprint(local, -SEE_THROUGH_INSET), :2]
        half = model.half_extents - SEE_THROUGH_INSET
        area = np.pi * half[0] ** 2 if model.round else 4.0 * half[0] * half[1]
        return occupied_cells(under, cell) > self.config.match.see_through * area / cell**2

    def _fit(self, matches: list[Match], body: Array) -> list[Match]:
        """Refine every match with the points ``body`` (x, y, h) [m] above the surface nearer
        to it than to any other; keep the good."""
        refine_cfg = self.config.refine
        if not matches or len(body) == 0:
            return []
        distances = np.full((len(matches), len(body)), np.inf)
        for k, m in enumerate(matches):
            local = m.model.local(body, m.placement)
            near = m.model.inside_footprint(local, refine_cfg.margin)
            near &= np.abs(local[:, 2]) < m.model.height / 2 + refine_cfg.margin
            distances[k, near] = np.abs(m.model.signed_distance(local[near]))
        owner = np.argmin(distances, axis=0)
        owned = np.isfinite(distances.min(axis=0))
        kept = []
        for k, m in enumerate(matches):
            placement, error = refine(
                m.model, m.placement, body[owned & (owner == k)], refine_cfg, m.through
            )
            if error <= refine_cfg.max_fit_error:
                kept.append(Match(m.model, placement, m.coverage, error))
        return kept

    @staticmethod
    def _header(stamp: float) -> Header:
        return Header("system_ref_frame", stamp)

    def _report(self, match: Match, surface: Surface, stamp: float) -> FoundObject:
        p = match.placement
        a, b, c = surface.coefficients
        z = a * p.x + b * p.y + c + p.base + match.model.height / 2
        pose = tf.yaw_pose(p.x, p.y, float(z), match.model.fold_yaw(p.yaw))
        return FoundObject(
            match.model.spec.id, PoseStamped(pose, self._header(stamp)), match.fit_error
        )


def _within(points: Array, low: Array, high: Array) -> Array:
    """The points (x, y, ...) [m] whose x, y lie within the box of corners ``low``, ``high``."""
    x, y = points[:, 0], points[:, 1]
    inside = x >= low[0]
    inside &= x <= high[0]
    inside &= y >= low[1]
    inside &= y <= high[1]
    # np.compress: a boolean row gather of 10⁵ points ~6 × faster than points[inside]
    return np.compress(inside, points, axis=0)

"""Find catalogue objects resting on the support surface in a point cloud.

1. The support surface: the largest horizontal plane above the floor (:mod:`.surface`).
2. What rests on it: points over the surface's seen region, between ``segment.min_height`` and
   ``segment.max_height`` above it. The robot is never over the table's seen region at those
   heights except when it reaches down; then the parts that do not look like a catalogue object
   from above are no match, and what floats (a held object, the gripper) shows the surface
   through its footprint and is refused.
3. Per catalogue object, the points at its top face's height are split into clusters and
   searched for placements of its top face (:mod:`.search`): on the surface, and on top of
   any catalogue object (a stack: the top face one object's height higher).
4. Every match is fitted to its model in 3D (:mod:`.refine`) with the points nearest to it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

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


class ObjectFinder:
    """Finds the support surface and the catalogue's objects on it (robot-agnostic)."""

    def __init__(self, catalogue: Catalogue[ObjectSpec], config: FinderConfig) -> None:
        self.catalogue = catalogue
        self.config = config
        self.models = {oid: ObjectModel(spec) for oid, spec in catalogue.items()}
        #: The heights [m] an object may rest at: the surface, or on top of a catalogue object.
        self._bases = (0.0, *sorted({m.height for m in self.models.values()}))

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
    ) -> FindReply:
        """Answer an object_finder request from ``points`` [m] in ``system_ref_frame``, seen at
        ``stamp`` [s, simulated]."""
        if not self.recognises(object_id):
            return self.unrecognised(object_id)
        surface = find_surface(points, self.config.surface, surface_ht)
        if surface is None:
            above = int(np.count_nonzero(points[:, 2] > self.config.surface.min_height))
            return FindReply(
                int(FindCode.OBJECT_NOT_FOUND),
                message=(
                    f"no horizontal surface of at least {self.config.surface.min_points} points "
                    f"above z {self.config.surface.min_height} m; the camera saw {len(points)} "
                    f"points, {above} of them above that height"
                ),
            )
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
        xyh = self._resting_points(points, surface)
        matches = self._match(wanted, xyh)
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

    def _resting_points(self, points: Points, surface: Surface) -> Array:
        """(x, y, h) of the points over the surface's region, from just below it to
        ``max_height`` above it."""
        h = surface.heights(points)
        near = (h > -self.config.match.layer) & (h < self.config.segment.max_height)
        xyh = np.column_stack([points[near, :2], h[near]])
        return xyh[surface.over(xyh)]

    def _match(self, models: list[ObjectModel], xyh: Array) -> list[Match]:
        seg, match_cfg = self.config.segment, self.config.match
        matches: list[Match] = []
        for base in self._bases:
            # what an object resting at this height would hide: the level it rests on
            free = cells(xyh[np.abs(xyh[:, 2] - base) < match_cfg.layer, :2], seg.cell)
            for model in models:
                layer = np.abs(xyh[:, 2] - base - model.height) < match_cfg.layer
                top = xyh[layer, :2]
                for group in clusters(top, 2 * seg.cell, seg.min_cluster_points):
                    for candidate in search(model, top[group], free, seg.cell, match_cfg):
                        placement = replace(candidate.placement, base=base)
                        matches.append(Match(model, placement, candidate.coverage))
        return [m for m in self._fit(matches, xyh) if not self._floating(m, xyh)]

    def _floating(self, match: Match, xyh: Array) -> bool:
        """Whether the surface shows through the match's footprint (it does not rest on it)."""
        model, cell = match.model, self.config.segment.cell
        level = xyh[np.abs(xyh[:, 2]) < self.config.match.layer]
        local = model.local(level, match.placement)
        under = level[model.inside_footprint(local, -SEE_THROUGH_INSET), :2]
        half = model.half_extents - SEE_THROUGH_INSET
        area = np.pi * half[0] ** 2 if model.round else 4.0 * half[0] * half[1]
        return occupied_cells(under, cell) > self.config.match.see_through * area / cell**2

    def _fit(self, matches: list[Match], xyh: Array) -> list[Match]:
        """Refine every match with the points nearer to it than to any other; keep the good."""
        refine_cfg = self.config.refine
        body = xyh[xyh[:, 2] > self.config.segment.min_height]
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
            placement, error = refine(m.model, m.placement, body[owned & (owner == k)], refine_cfg)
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

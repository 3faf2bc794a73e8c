"""The robot self-filter: which points of a cloud lie on the robot's links (as MoveIt's
robot_self_filter does for a depth sensor).

The robot's kinematic model (:class:`robots.kinematics.LinkPoses`, pinocchio over the derived
URDF without meshes) places every link at a joint state; each link's cheap shapes
(:func:`robots.link_shapes.link_shapes`: k-DOPs from its meshes, its primitives), padded by
``margin``, contain its points. The model is built lazily (16–22 ms of CPU once the shapes are
cached, 2–9 s the first time on a machine), not at the service's start:
:meth:`SelfFilter.build` runs in the background once the service is ready. Never the
simulator's ground truth: the joint state the fleet publishes, and the robot's URDF.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from objectgrabber import transforms as tf
from robots.spec import RobotSpec
from schemas.trajectory import JointState
from services.object_finder.models import Array

#: Shape kinds as codes, in :class:`_Model`'s arrays.
_BOX, _CYLINDER, _SPHERE = 0, 1, 2
_KINDS = {"box": _BOX, "cylinder": _CYLINDER, "sphere": _SPHERE}


class _Model:
    """The kinematic model and the shapes as arrays (one row per shape)."""

    def __init__(self, spec: RobotSpec) -> None:
        # here, not with the service: its start imports none of them (see SelfFilter.build)
        from objectgrabber.frame_tree import FrameTree
        from robots.kinematics import LinkPoses, kinematic_urdf
        from robots.link_shapes import DIAGONALS, link_shapes

        self.poses = LinkPoses(kinematic_urdf(spec))
        shapes = [s for s in link_shapes(spec) if s.link in set(self.poses.links)]
        self.links = [s.link for s in shapes]
        self.kinds = np.array([_KINDS[s.kind] for s in shapes], dtype=int)
        self.centres = np.array([s.centre for s in shapes], dtype=float).reshape(-1, 3)
        self.rotations = np.array([s.rotation for s in shapes], dtype=float).reshape(-1, 3, 3)
        self.halves = np.array([s.half for s in shapes], dtype=float).reshape(-1, 3)
        self.radii = np.array([s.radius for s in shapes], dtype=float)
        #: the k-DOPs' diagonal directions, and each mesh piece's extents along them
        self.directions = DIAGONALS
        self.diagonals = np.array(
            [s.diagonal or (np.inf,) * len(DIAGONALS) for s in shapes], dtype=float
        ).reshape(-1, len(DIAGONALS))
        # the URDF's root link in system_ref_frame: the robot's base pose in world, then world
        # in system_ref_frame (the robot's static frames)
        world_root = tf.from_rpy(spec.base.xyz, spec.base.rpy)
        self.root = FrameTree(spec.frames).lookup("system_ref_frame", "world") @ world_root

    def placed(self, state: JointState) -> tuple[Array, Array]:
        """Every shape's centre (n, 3) [m] and axes (n, 3, 3) in ``system_ref_frame`` at the
        joint ``state``."""
        self.poses.update(state.stamp, state.name, state.position)
        poses = self.poses.all_poses()
        links = np.array([self.root @ poses[link] for link in self.links]).reshape(-1, 4, 4)
        rotations = links[:, :3, :3]
        centres = np.einsum("nij,nj->ni", rotations, self.centres) + links[:, :3, 3]
        return centres, np.einsum("nij,njk->nik", rotations, self.rotations)


class SelfFilter:
    """Which points lie within ``margin`` [m] of the robot's links at a joint state."""

    def __init__(self, spec: RobotSpec, margin: float) -> None:
        self.spec = spec
        self.margin = margin
        self._model: _Model | None = None
        self._lock = threading.Lock()

    def build(self) -> None:
        """Load the kinematic model and the link shapes, once (the first :meth:`robot_points`
        does it otherwise)."""
        with self._lock:
            if self._model is None:
                self._model = _Model(self.spec)

    def _built(self) -> _Model:
        self.build()
        assert self._model is not None
        return self._model

    @property
    def shapes(self) -> int:
        """How many shapes the robot is made of."""
        return len(self._built().links)

    def robot_points(self, points: Array, state: JointState) -> NDArray[np.bool_]:
        """Which of ``points`` (n, 3) [m, system_ref_frame] lie in a link's shape grown by the
        margin, the links placed at joint ``state``."""
        model = self._built()
        with self._lock:  # the model's joint positions are shared
            centres, axes = model.placed(state)
        inside = np.zeros(len(points), dtype=bool)
        if len(points) == 0:
            return inside
        m = self.margin
        reach = model.radii + m
        # only the shapes whose bounding sphere meets the points' bounding box
        gap = np.maximum(points.min(axis=0) - centres, 0.0) + np.maximum(
            centres - points.max(axis=0), 0.0
        )
        meets = np.einsum("ij,ij->i", gap, gap) <= reach**2
        for k in np.flatnonzero(meets):
            offset = points - centres[k]
            near = np.einsum("ij,ij->i", offset, offset) <= reach[k] ** 2
            if not np.any(near):
                continue
            local = offset[near] @ axes[k]
            half = model.halves[k]
            kind = model.kinds[k]
            if kind == _BOX:
                hit = np.all(np.abs(local) <= half + m, axis=1)
                if np.isfinite(model.diagonals[k, 0]):  # a mesh's piece: its k-DOP
                    hit &= np.all(
                        np.abs(local @ model.directions.T) <= model.diagonals[k] + m, axis=1
                    )
            elif kind == _CYLINDER:
                radial = np.hypot(local[:, 0], local[:, 1])
                hit = (radial <= half[0] + m) & (np.abs(local[:, 2]) <= half[2] + m)
            else:
                hit = np.einsum("ij,ij->i", local, local) <= (half[0] + m) ** 2
            inside[np.flatnonzero(near)[hit]] = True
        return inside


def nearest_state(states: Sequence[JointState], stamp: float) -> JointState | None:
    """Of ``states`` (oldest first), the one whose stamp [s] is nearest ``stamp``; only those
    since the simulated clock last went back (a reset), None when there are none."""
    start = 0
    for k in range(1, len(states)):
        if states[k].stamp < states[k - 1].stamp:
            start = k
    recent = states[start:]
    if not recent:
        return None
    return min(recent, key=lambda s: abs(s.stamp - stamp))

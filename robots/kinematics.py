"""The robot's link poses from its joint states, as robot_state_publisher feeds tf2.

Shared by the frames service (its moving frames) and object_finder (its robot self-filter).
:class:`LinkPoses` holds the robot's kinematic tree (pinocchio, from the derived URDF with its
visual and collision elements dropped: no mesh is parsed, so it loads in milliseconds) and the
latest joint positions; :meth:`LinkPoses.pose` is a link's pose relative to another link (the
one the static frame tree places in ``world``, e.g. the UR10's ``base_link``);
:meth:`LinkPoses.all_poses` is every link's pose in the root link at once.
"""

from __future__ import annotations

import threading
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from robots.spec import RobotSpec
from robots.urdf import derived_urdf_text
from schemas.trajectory import JointState

#: A 4 × 4 homogeneous transform.
Matrix = NDArray[np.float64]


class NoJointStatesError(Exception):
    """A moving frame was asked for before any joint state arrived."""


def kinematic_urdf(spec: RobotSpec) -> str:
    """The robot's derived URDF without visual and collision elements (links, joints,
    inertias only)."""
    robot = ET.fromstring(derived_urdf_text(spec, visuals=False))  # no mesh converted or hashed
    for link in robot.iter("link"):
        for child in [c for c in link if c.tag in ("visual", "collision")]:
            link.remove(child)
    return ET.tostring(robot, encoding="unicode")


class LinkPoses:
    """Every URDF link's pose in the root link, at the latest joint positions; thread-safe."""

    def __init__(
        self, urdf_text: str, source: Callable[[], JointState | None] | None = None
    ) -> None:
        """``source``: gives the latest joint_states message (or None), asked at each
        :meth:`pose` — so a stream nobody looks up costs nothing; without it, :meth:`update`
        feeds the joints."""
        self._model = pin.buildModelFromXML(urdf_text)
        self._source = source
        self._seen: JointState | None = None
        self._data = self._model.createData()
        self.links = sorted(str(f.name) for f in self._model.frames if f.type == pin.FrameType.BODY)
        self._q = pin.neutral(self._model)
        self._stamp: float | None = None
        self._dirty = False
        self._lock = threading.Lock()

    @property
    def stamp(self) -> float | None:
        """Simulated time [s] of the latest joint positions, None before the first."""
        self._pull()
        return self._stamp

    def _pull(self) -> None:
        """Take the source's latest joint_states, if it has a new one."""
        if self._source is None:
            return
        latest = self._source()
        if latest is not None and latest is not self._seen:
            self._seen = latest
            self.update(latest.stamp, latest.name, latest.position)

    def update(self, stamp: float, names: Sequence[str], positions: Sequence[float]) -> None:
        """New joint positions [rad or m] by joint name (names the model lacks are ignored);
        cheap: the forward kinematics waits for the next :meth:`pose`."""
        with self._lock:
            for name, value in zip(names, positions, strict=False):
                if not self._model.existJointName(name):
                    continue
                joint = self._model.joints[self._model.getJointId(name)]
                if joint.nq == 2:  # a continuous joint: (cos, sin)
                    self._q[joint.idx_q : joint.idx_q + 2] = (np.cos(value), np.sin(value))
                elif joint.nq == 1:
                    self._q[joint.idx_q] = value
            self._stamp = stamp
            self._dirty = True

    def _forward(self, link: str) -> None:
        """Bring the frames' placements up to the latest joint positions (under the lock)."""
        if self._stamp is None:
            raise NoJointStatesError(
                f"{link!r} moves with the arm and no joint_states arrived yet (is the "
                "executor running?)"
            )
        if self._dirty:  # forward kinematics only when asked, not per message
            pin.framesForwardKinematics(self._model, self._data, self._q)
            self._dirty = False

    def all_poses(self) -> dict[str, Matrix]:
        """Every link's pose (4×4) in the root link at the latest joint positions."""
        self._pull()
        with self._lock:
            self._forward("every link")
            frames, body = self._data.oMf, pin.FrameType.BODY
            return {
                str(f.name): np.array(frames[k].homogeneous, dtype=float)
                for k, f in enumerate(self._model.frames)
                if f.type == body
            }

    def pose(self, link: str, anchor: str) -> Matrix:
        """The pose of ``link`` in link ``anchor`` (4×4) at the latest joint positions."""
        self._pull()
        with self._lock:
            self._forward(link)
            frames = self._data.oMf
            body = pin.FrameType.BODY
            placement = frames[self._model.getFrameId(anchor, body)].actInv(
                frames[self._model.getFrameId(link, body)]
            )
            return np.asarray(placement.homogeneous, dtype=float)

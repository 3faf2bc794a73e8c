"""Collision checking of joint paths against the world and the robot itself (PyBullet DIRECT).

The checker owns a private PyBullet DIRECT client holding the derived URDF (PyBullet's convex
hulls of its meshes), one static body per :class:`~services.cart_move.world.Obstacle` and,
when the arm holds something, a body for the :class:`~services.cart_move.world.AttachedObject`
moved with the tool. A configuration is checked with one ``performCollisionDetection``;
pairs that can never matter are filtered inside PyBullet once:

* robot links that do not move with the arm (UR10 pedestal and base, Baxter torso, head,
  pedestal, left arm) against the world and against each other;
* links of one rigid group (joined by fixed joints) and of neighbouring groups (one joint
  apart), which touch by construction (the pedestal sits just under base_link).

Intended contacts are data (:class:`AllowedContacts`): pairs of names that may touch along the
whole path, or only near its start or end (the held object on the table at the place pose).
Names are robot link names, obstacle names (``table`` covers ``table/column``), the attached
object's name, or the groups ``gripper`` (every link after the last arm link: cup or fingers)
and ``attached``.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import sys
import threading
import tomllib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np
import pybullet
from numpy.typing import NDArray

from objectgrabber.transforms import Matrix, from_rpy, quaternion_xyzw
from robots.spec import FingersHardware, RobotSpec
from robots.urdf import derived_urdf
from services.cart_move.errors import CollisionError, MotionError
from services.cart_move.world import AttachedObject, Obstacle, Shape, model_of

FloatArray = NDArray[np.float64]

#: Group names usable in :class:`AllowedContacts`.
GRIPPER = "gripper"
ATTACHED = "attached"
#: Default largest joint change between two checked configurations [rad].
DEFAULT_RESOLUTION = 0.02
#: Random configurations sampled to find pairs that touch (nearly) always, and that share.
_ALWAYS_SAMPLES = 200
_ALWAYS_SHARE = 0.95
_PAIRS_FILE = Path(__file__).with_name("self_collision.toml")
#: Where unused held-object bodies wait, far from everything [m].
_PARKED = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, -1000.0], [0, 0, 0, 1.0]])
#: Random configurations over which :meth:`CollisionChecker.lever_arms` are measured.
_LEVER_SAMPLES = 64
#: Contacts closer than this are reported by PyBullet at all [m] (bounds ``clearance``).
_BREAKING_THRESHOLD = 0.02


def pair(a: str, b: str) -> frozenset[str]:
    """An unordered pair of names for :class:`AllowedContacts`."""
    return frozenset((a, b))


@dataclass(frozen=True)
class AllowedContacts:
    """Intended contacts: ``always`` on the whole path, ``near_start`` / ``near_end`` only while
    the tool is within ``zone`` [m] of the path's first / last tool position."""

    always: frozenset[frozenset[str]] = frozenset()
    near_start: frozenset[frozenset[str]] = frozenset()
    near_end: frozenset[frozenset[str]] = frozenset()
    zone: float = 0.01


@dataclass(frozen=True)
class Contact:
    """A contact between ``a`` and ``b`` (link or obstacle names): signed distance [m], where."""

    a: str
    b: str
    distance: float
    position: tuple[float, float, float]


@dataclass
class _Body:
    uid: int
    shape: Shape
    size: tuple[float, ...]
    name: str = ""
    links: dict[int, str] = field(default_factory=dict)


class CollisionChecker:
    """Checks arm configurations and joint paths of one robot against a world of obstacles."""

    def __init__(
        self,
        spec: RobotSpec,
        urdf: Path | None = None,
        other_joints: Mapping[str, float] | None = None,
        clearance: float = 0.0,
        tolerance: float = 1e-4,
    ) -> None:
        """Load the robot; ``clearance`` [m] is the gap required between bodies that may not
        touch, ``tolerance`` [m] the penetration ignored as numerical noise."""
        if not 0.0 <= clearance < _BREAKING_THRESHOLD:
            raise MotionError(f"clearance must be in [0, {_BREAKING_THRESHOLD}) m, got {clearance}")
        self.spec = spec
        self.clearance = clearance
        self.tolerance = tolerance
        self._lock = threading.RLock()
        self._client = _connect()
        pybullet.setPhysicsEngineParameter(
            contactBreakingThreshold=_BREAKING_THRESHOLD, physicsClientId=self._client
        )
        base = from_rpy(spec.base.xyz, spec.base.rpy)
        path = urdf if urdf is not None else derived_urdf(spec.name, visuals=False)
        with _quiet():
            self._robot = pybullet.loadURDF(
                str(path),
                base[:3, 3].tolist(),
                quaternion_xyzw(base).tolist(),
                useFixedBase=True,
                flags=pybullet.URDF_USE_SELF_COLLISION,
                physicsClientId=self._client,
            )
        self._read_structure()
        #: The joints outside the arm as last set [rad or m] (set again only when they change).
        self._other: dict[str, float] = {}
        #: The world last set by :meth:`set_world` (names, shapes, sizes, pose bytes), None
        #: while none is, or while one is being set.
        self._world_key: tuple[tuple[str, str, tuple[float, ...], bytes], ...] | None = None
        self._set_defaults(other_joints or {})
        self._filter_robot_pairs()
        self._obstacles: dict[str, _Body] = {}
        self._levers: FloatArray | None = None
        self._attached: _Body | None = None
        self._held_bodies: dict[tuple[str, tuple[float, ...]], _Body] = {}
        self._attached_offset: tuple[list[float], list[float]] = ([0.0] * 3, [0.0, 0.0, 0.0, 1.0])

    # ----------------------------------------------------------------- structure

    def _read_structure(self) -> None:
        client, robot = self._client, self._robot
        count = pybullet.getNumJoints(robot, physicsClientId=client)
        self._link_count = count
        base_name = pybullet.getBodyInfo(robot, physicsClientId=client)[0].decode()
        self.link_names: dict[int, str] = {-1: base_name}
        self._joint_index: dict[str, int] = {}
        parent: dict[int, int] = {}
        moving_joint: dict[int, bool] = {}
        for i in range(count):
            info = pybullet.getJointInfo(robot, i, physicsClientId=client)
            self._joint_index[info[1].decode()] = i
            self.link_names[i] = info[12].decode()
            parent[i] = info[16]
            moving_joint[i] = info[2] != pybullet.JOINT_FIXED
        missing = [j for j in self.spec.arm.joints if j not in self._joint_index]
        if missing:
            raise MotionError(f"{self.spec.name}: arm joints {missing} not in the URDF")
        self._arm = [self._joint_index[j] for j in self.spec.arm.joints]
        # Links that move with the arm: an arm joint on the way to the base.
        arm = set(self._arm)
        self._moving: set[int] = set()
        for link in range(count):
            node = link
            while node != -1:
                if node in arm:
                    self._moving.add(link)
                    break
                node = parent[node]
        # Rigid groups: links joined by fixed joints share the group of their parent.
        group: dict[int, int] = {-1: -1}
        group_parent: dict[int, int] = {}
        for link in range(count):
            if moving_joint[link]:
                group[link] = link
                group_parent[link] = group[parent[link]]
            else:
                group[link] = group[parent[link]]
        self._group = group
        self._group_parent = group_parent
        self._parents = parent
        last = self._arm[-1]
        self.gripper_links: frozenset[str] = frozenset(
            self.link_names[link] for link in range(count) if _descends(link, last, parent)
        )
        self._has_geometry = {
            link
            for link in range(-1, count)
            if pybullet.getCollisionShapeData(robot, link, physicsClientId=client)
        }
        self._tool_link = self._link_index(self.spec.arm.tool_link)

    def _link_index(self, name: str) -> int:
        for index, link in self.link_names.items():
            if link == name:
                return index
        raise MotionError(
            f"{self.spec.name}: link {name!r} not in the URDF; links: "
            f"{', '.join(sorted(self.link_names.values()))}"
        )

    def _adjacent(self, a: int, b: int) -> bool:
        ga, gb = self._group[a], self._group[b]
        return ga == gb or self._group_parent.get(ga) == gb or self._group_parent.get(gb) == ga

    def _set_defaults(self, other_joints: Mapping[str, float]) -> None:
        defaults: dict[str, float] = {}
        hardware = self.spec.gripper_hardware
        if isinstance(hardware, FingersHardware):
            # Open fingers: each finger joint at the limit its multiplier opens toward.
            for joint, multiplier in zip(hardware.joints, hardware.multipliers, strict=True):
                if joint in self._joint_index:
                    info = pybullet.getJointInfo(
                        self._robot, self._joint_index[joint], physicsClientId=self._client
                    )
                    defaults[joint] = info[9] if multiplier > 0 else info[8]
        defaults.update(other_joints)
        self.set_other_joints(defaults)

    @property
    def known_joints(self) -> frozenset[str]:
        """Every movable joint of the robot model (arm and others)."""
        return frozenset(self._joint_index)

    def set_other_joints(self, positions: Mapping[str, float]) -> None:
        """Set joints outside the arm [rad or m] (Baxter's left arm, head, fingers)."""
        unknown = [j for j in positions if j not in self._joint_index]
        if unknown:
            raise MotionError(
                f"{self.spec.name}: unknown joints {unknown}; known: {', '.join(self._joint_index)}"
            )
        with self._lock:
            for joint, value in positions.items():
                if self._other.get(joint) == float(value):
                    continue  # already there (only this class moves these joints)
                pybullet.resetJointState(
                    self._robot,
                    self._joint_index[joint],
                    float(value),
                    physicsClientId=self._client,
                )
                self._other[joint] = float(value)

    def _filter_robot_pairs(self) -> None:
        """Disable self-collision pairs that never matter (see the module docstring)."""
        links = sorted(self._has_geometry)
        by_name = {self.link_names[i]: i for i in links}
        disabled: set[tuple[int, int]] = set()
        for i, a in enumerate(links):
            for b in links[i + 1 :]:
                still = a not in self._moving and b not in self._moving
                if still or self._adjacent(a, b):
                    disabled.add((a, b))
        for name_a, name_b in _listed_pairs(self.spec.name):
            if name_a in by_name and name_b in by_name:
                a, b = sorted((by_name[name_a], by_name[name_b]))
                disabled.add((a, b))
        for a, b in disabled:
            self._disable(a, b)
        # Touching at the waiting pose ("default") or nearly everywhere ("always").
        waiting = np.asarray(self.spec.arm.waiting_pose, dtype=float)
        rng = np.random.default_rng(0)
        lower, upper = self._arm_limits()
        counts: dict[tuple[int, int], int] = {}
        for index in range(_ALWAYS_SAMPLES + 1):
            q = waiting if index == 0 else rng.uniform(lower, upper)
            self._set_arm(q)
            pybullet.performCollisionDetection(physicsClientId=self._client)
            seen = {
                (min(p[3], p[4]), max(p[3], p[4]))
                for p in pybullet.getContactPoints(
                    self._robot, self._robot, physicsClientId=self._client
                )
                if p[8] < -self.tolerance
            }
            for key in seen:
                if index == 0:
                    disabled.add(key)
                    self._disable(*key)
                else:
                    counts[key] = counts.get(key, 0) + 1
        for key, count in counts.items():
            if count >= _ALWAYS_SHARE * _ALWAYS_SAMPLES and key not in disabled:
                disabled.add(key)
                self._disable(*key)
        self._set_arm(waiting)
        #: Self-collision pairs not checked (link names), for review.
        self.disabled_pairs: frozenset[frozenset[str]] = frozenset(
            frozenset((self.link_names[a], self.link_names[b])) for a, b in disabled
        )

    def _disable(self, a: int, b: int) -> None:
        pybullet.setCollisionFilterPair(
            self._robot, self._robot, a, b, 0, physicsClientId=self._client
        )

    def _arm_limits(self) -> tuple[FloatArray, FloatArray]:
        lower, upper = [], []
        for index in self._arm:
            info = pybullet.getJointInfo(self._robot, index, physicsClientId=self._client)
            low, high = float(info[8]), float(info[9])
            if high <= low:  # continuous joint
                low, high = -np.pi, np.pi
            lower.append(max(low, -np.pi))
            upper.append(min(high, np.pi))
        return np.asarray(lower), np.asarray(upper)

    # ------------------------------------------------------------------- world

    def set_world(self, obstacles: Sequence[Obstacle]) -> None:
        """Replace the world by ``obstacles`` (bodies are reused when shape and size match;
        nothing is done when every obstacle's name, shape, size and pose is the same as in the
        world last set, as between two requests to a scene that did not change)."""
        key = tuple(
            (o.name, o.shape, tuple(o.size), np.asarray(o.pose, dtype=float).tobytes())
            for o in obstacles
        )
        with self._lock:
            if key == self._world_key:
                return
            self._world_key = None  # until this world is wholly set
            names = [o.name for o in obstacles]
            if len(set(names)) != len(names):
                raise MotionError(f"obstacle names must be unique, got {names}")
            for name in list(self._obstacles):
                body = self._obstacles[name]
                keep = next((o for o in obstacles if o.name == name), None)
                if keep is None or keep.shape != body.shape or tuple(keep.size) != body.size:
                    pybullet.removeBody(body.uid, physicsClientId=self._client)
                    del self._obstacles[name]
            for obstacle in obstacles:
                if obstacle.name not in self._obstacles:
                    body = self._make_body(obstacle.name, obstacle.shape, obstacle.size, mass=0.0)
                    self._obstacles[obstacle.name] = body
                    for link in range(-1, self._link_count):
                        if link not in self._moving:
                            pybullet.setCollisionFilterPair(
                                body.uid, self._robot, -1, link, 0, physicsClientId=self._client
                            )
                _place(self._client, self._obstacles[obstacle.name].uid, obstacle.pose)
            self._world_key = key

    @property
    def obstacles(self) -> list[str]:
        """Names of the obstacles in the world."""
        return list(self._obstacles)

    def _make_body(self, name: str, shape: Shape, size: tuple[float, ...], mass: float) -> _Body:
        client = self._client
        if shape == "box":
            half = [float(s) / 2.0 for s in size]
            col = pybullet.createCollisionShape(
                pybullet.GEOM_BOX, halfExtents=half, physicsClientId=client
            )
        else:
            col = pybullet.createCollisionShape(
                pybullet.GEOM_CYLINDER,
                radius=float(size[0]) / 2.0,
                height=float(size[1]),
                physicsClientId=client,
            )
        uid = pybullet.createMultiBody(
            baseMass=mass, baseCollisionShapeIndex=col, physicsClientId=client
        )
        return _Body(uid, shape, tuple(float(s) for s in size), name)

    def _set_attached(self, attached: AttachedObject | None) -> None:
        """Make ``attached`` the held body (bodies are kept per shape and parked when unused)."""
        key = None if attached is None else (attached.shape, tuple(float(v) for v in attached.size))
        current = self._attached
        if current is not None and (current.shape, current.size) != key:
            _place(self._client, current.uid, _PARKED)
            self._attached = None
        if attached is None or key is None:
            return
        body = self._held_bodies.get(key)
        if body is None:
            # A (never simulated) mass makes PyBullet report its contacts with static bodies.
            body = self._make_body(attached.name, attached.shape, attached.size, mass=1.0)
            for link in range(-1, self._link_count):
                if link not in self._moving or self.link_names[link] in self.gripper_links:
                    pybullet.setCollisionFilterPair(
                        body.uid, self._robot, -1, link, 0, physicsClientId=self._client
                    )
            self._held_bodies[key] = body
        body.name = attached.name
        self._attached = body
        offset = attached.T_tool_object
        self._attached_offset = (offset[:3, 3].tolist(), quaternion_xyzw(offset).tolist())

    # ------------------------------------------------------------------ checks

    def _set_arm(self, q: FloatArray) -> None:
        pybullet.resetJointStatesMultiDof(
            self._robot,
            self._arm,
            [[v] for v in np.asarray(q, dtype=float).tolist()],
            physicsClientId=self._client,
        )

    def tool_pose(self, q: Sequence[float] | FloatArray) -> Matrix:
        """World pose of the tool link at arm joints ``q`` [rad] (PyBullet's FK)."""
        with self._lock:
            self._set_arm(np.asarray(q, dtype=float))
            return self._tool_pose()

    def _tool_pose(self) -> Matrix:
        state = pybullet.getLinkState(
            self._robot,
            self._tool_link,
            computeForwardKinematics=True,
            physicsClientId=self._client,
        )
        pose = np.eye(4)
        pose[:3, :3] = np.asarray(pybullet.getMatrixFromQuaternion(state[5]), dtype=float).reshape(
            3, 3
        )
        pose[:3, 3] = state[4]
        return pose

    def _name(self, uid: int, link: int) -> str:
        if uid == self._robot:
            return self.link_names[link]
        if self._attached is not None and uid == self._attached.uid:
            return self._attached.name
        for body in self._obstacles.values():
            if body.uid == uid:
                return body.name
        return f"body{uid}"

    def _expand(
        self, pairs: Iterable[frozenset[str]], attached: AttachedObject | None
    ) -> set[frozenset[str]]:
        out: set[frozenset[str]] = set()
        for p in pairs:
            names = sorted(p) if len(p) == 2 else [next(iter(p))] * 2
            sides: list[set[str]] = []
            for name in names:
                if name == GRIPPER:
                    sides.append(set(self.gripper_links))
                elif name == ATTACHED:
                    sides.append({attached.name} if attached is not None else set())
                else:
                    sides.append({name})
            out.update(frozenset((a, b)) for a in sides[0] for b in sides[1])
        return out

    def contacts(
        self, q: Sequence[float] | FloatArray, attached: AttachedObject | None = None
    ) -> list[Contact]:
        """Every contact (closer than ``clearance``) at arm joints ``q`` [rad], none filtered
        by intention; pairs that never matter (see the module docstring) are not reported."""
        with self._lock:
            self._set_attached(attached)
            return self._contacts(np.asarray(q, dtype=float), attached)

    def _contacts(
        self, q: FloatArray, attached: AttachedObject | None, clearance: float | None = None
    ) -> list[Contact]:
        self._set_arm(q)
        if attached is not None and self._attached is not None:
            state = pybullet.getLinkState(
                self._robot,
                self._tool_link,
                computeForwardKinematics=True,
                physicsClientId=self._client,
            )
            position, orientation = pybullet.multiplyTransforms(
                state[4], state[5], *self._attached_offset
            )
            pybullet.resetBasePositionAndOrientation(
                self._attached.uid, position, orientation, physicsClientId=self._client
            )
        pybullet.performCollisionDetection(physicsClientId=self._client)
        limit = (self.clearance if clearance is None else clearance) - self.tolerance
        found: list[Contact] = []
        for point in pybullet.getContactPoints(physicsClientId=self._client):
            if point[8] >= limit:
                continue
            a, b = self._name(point[1], point[3]), self._name(point[2], point[4])
            found.append(Contact(a, b, float(point[8]), tuple(point[5])))
        return found

    def check_path(
        self,
        path: FloatArray,
        attached: AttachedObject | None = None,
        allowed: AllowedContacts | None = None,
        resolution: float = DEFAULT_RESOLUTION,
        clearance: float | None = None,
        sweep: float | None = None,
    ) -> None:
        """Check joint path ``path`` (n×dof, [rad]) at ``resolution`` [rad]: samples closer
        than that to a checked one are skipped, samples farther apart are interpolated linearly
        (no joint moves more than ``resolution`` between two checked configurations).

        With ``sweep`` [m] the samples are also spaced so that no point of the arm (or of
        ``attached``) moves more than ``sweep`` between two checked configurations (a bound by
        :meth:`lever_arms`): a path whose checked samples keep ``clearance`` [m] (default: the
        checker's) from every obstacle then keeps ``clearance − sweep / 2`` everywhere between
        them. A joint step of 0.02 rad moves Baxter's fingertips up to ~3 cm: a thin bar can
        pass between two samples checked by joint resolution alone.

        Raises :class:`CollisionError` at a contact that ``allowed`` does not permit; the
        samples are checked coarse to fine (every 2^k-th first), which finds a collision in a
        few checks where checking in order would go most of the way to it first.
        """
        rules = allowed or AllowedContacts()
        limit = self.clearance if clearance is None else clearance
        if not 0.0 <= limit < _BREAKING_THRESHOLD:
            raise MotionError(f"clearance must be in [0, {_BREAKING_THRESHOLD}) m, got {limit}")
        weights = None
        if sweep is not None:
            if not sweep > 0.0:
                raise MotionError(f"sweep must be positive [m], got {sweep}")
            weights = self.lever_arms(attached) / sweep
        points = np.atleast_2d(np.asarray(path, dtype=float))
        qs = _densify(_thin(points, resolution, weights), resolution, weights)
        robot = set(self.link_names.values())
        own_limit = self.clearance - self.tolerance
        with self._lock:
            self._set_attached(attached)
            always = self._expand(rules.always, attached)
            near_start = always | self._expand(rules.near_start, attached)
            near_end = always | self._expand(rules.near_end, attached)
            start_pos = end_pos = np.zeros(3)
            if rules.near_start or rules.near_end:
                self._set_arm(qs[0])
                start_pos = self._tool_pose()[:3, 3]
                self._set_arm(qs[-1])
                end_pos = self._tool_pose()[:3, 3]
            for index in _coarse_first(len(qs)).tolist():
                q = qs[index]
                contacts = [
                    c
                    for c in self._contacts(q, attached, max(limit, self.clearance))
                    if not (c.a in robot and c.b in robot and c.distance >= own_limit)
                ]
                if not contacts:
                    continue
                permitted = always
                if rules.near_start or rules.near_end:
                    tool = self._tool_pose()[:3, 3]
                    if rules.near_start and np.linalg.norm(tool - start_pos) <= rules.zone:
                        permitted = permitted | near_start
                    if rules.near_end and np.linalg.norm(tool - end_pos) <= rules.zone:
                        permitted = permitted | near_end
                for contact in contacts:
                    if _permitted(contact, permitted):
                        continue
                    fraction = index / max(1, len(qs) - 1)
                    raise CollisionError(
                        f"{contact.a} and {contact.b} collide at {fraction:.0%} of the path "
                        f"(distance {contact.distance * 1e3:.1f} mm at "
                        f"({contact.position[0]:.3f}, {contact.position[1]:.3f}, "
                        f"{contact.position[2]:.3f}) m; required ≥ {limit * 1e3:.1f} mm)"
                        f"; allowed contacts: {_describe(rules)}",
                        sample=index,
                        pair=(contact.a, contact.b),
                    )

    def lever_arms(self, attached: AttachedObject | None = None) -> FloatArray:
        """For each arm joint, a bound [m] on the distance from its axis to any point of the
        geometry it moves (links after it, and ``attached``): a joint step Δq_i moves no point
        farther than Σ_i lever_i · |Δq_i|. Measured once over random configurations (link
        bounding boxes, 10 % added), plus the held object's reach from the tool."""
        with self._lock:
            if self._levers is None:
                self._levers = self._measure_levers()
            levers = self._levers.copy()
        if attached is not None:
            offset = attached.T_tool_object[:3, 3]
            levers += float(np.linalg.norm(offset)) + 0.5 * float(np.linalg.norm(attached.size))
        return levers

    def _measure_levers(self) -> FloatArray:
        client, robot = self._client, self._robot
        lower, upper = self._arm_limits()
        rng = np.random.default_rng(1)
        levers = np.zeros(len(self._arm))
        children = [
            [
                link
                for link in self._has_geometry
                if link == joint or _descends(link, joint, self._parents)
            ]
            for joint in self._arm
        ]
        for index in range(_LEVER_SAMPLES):
            q = (
                np.asarray(self.spec.arm.waiting_pose, dtype=float)
                if index == 0
                else rng.uniform(lower, upper)
            )
            self._set_arm(q)
            for i, joint in enumerate(self._arm):
                state = pybullet.getLinkState(
                    robot, joint, computeForwardKinematics=True, physicsClientId=client
                )
                # the joint's axis passes through its link frame's origin (URDF joint frame)
                origin = np.asarray(state[4], dtype=float)
                for link in children[i]:
                    low, high = (
                        np.asarray(v, dtype=float)
                        for v in pybullet.getAABB(robot, link, physicsClientId=client)
                    )
                    corners = np.array(list(itertools.product(*zip(low, high, strict=True))))
                    reach = float(np.max(np.linalg.norm(corners - origin, axis=1)))
                    levers[i] = max(levers[i], reach)
        self._set_arm(np.asarray(self.spec.arm.waiting_pose, dtype=float))
        return levers * 1.1

    def validity(
        self,
        attached: AttachedObject | None = None,
        allowed: AllowedContacts | None = None,
        margin: float = 0.0,
    ) -> Callable[[FloatArray], bool]:
        """A test of single configurations for a path search: True when the arm at joints q
        [rad] (holding ``attached``) touches nothing but what ``allowed.always`` permits, and
        keeps ``margin`` [m] (< 0.02) from every obstacle (its own links: the clearance)."""
        if not 0.0 <= margin < _BREAKING_THRESHOLD:
            raise MotionError(f"margin must be in [0, {_BREAKING_THRESHOLD}) m, got {margin}")
        rules = allowed or AllowedContacts()
        robot = set(self.link_names.values())
        own_limit = self.clearance - self.tolerance
        with self._lock:
            permitted = self._expand(rules.always, attached)

        def valid(q: FloatArray) -> bool:
            with self._lock:
                self._set_attached(attached)
                contacts = self._contacts(q, attached, max(margin, self.clearance))
            for contact in contacts:
                if _permitted(contact, permitted):
                    continue
                if contact.a in robot and contact.b in robot and contact.distance >= own_limit:
                    continue  # the margin is kept from obstacles, not between the arm's links
                return False
            return True

        return valid

    def close(self) -> None:
        """Disconnect the private PyBullet client."""
        with self._lock:
            if self._client >= 0:
                pybullet.disconnect(physicsClientId=self._client)
                self._client = -1


@cache
def _listed_pairs(robot: str) -> tuple[tuple[str, str], ...]:
    """The self-collision pairs ``self_collision.toml`` disables for ``robot``."""
    data = tomllib.loads(_PAIRS_FILE.read_text())
    entries = data.get(robot, {}).get("disabled", [])
    for entry in entries:
        if len(entry) != 2:
            raise MotionError(f"{_PAIRS_FILE.name} [{robot}]: expected pairs of links, got {entry}")
    return tuple((str(a), str(b)) for a, b in entries)


def _permitted(contact: Contact, permitted: set[frozenset[str]]) -> bool:
    """Whether ``contact`` is one of the ``permitted`` pairs (by link, part or model name)."""
    names = frozenset((contact.a, contact.b))
    return names in permitted or frozenset((model_of(contact.a), model_of(contact.b))) in permitted


def _descends(link: int, ancestor: int, parent: Mapping[int, int]) -> bool:
    node = parent[link]
    while node != -1:
        if node == ancestor:
            return True
        node = parent[node]
    return False


def _step_sizes(delta: FloatArray, resolution: float, weights: FloatArray | None) -> FloatArray:
    """Each step of ``delta`` (n×dof) in units of the allowed step: the largest joint change
    over ``resolution`` [rad], and (``weights`` [1/rad]) the weighted sum Σ w_i |Δq_i| if
    that is larger."""
    by_joint = np.max(np.abs(delta), axis=1) / resolution
    if weights is None:
        return by_joint
    return np.maximum(by_joint, np.abs(delta) @ weights)


def _thin(path: FloatArray, resolution: float, weights: FloatArray | None = None) -> FloatArray:
    """``path`` without the samples it does not need at ``resolution`` [rad]: the first and
    last samples and as few between as keep every stretch of dropped samples within
    ``resolution`` (largest joint travel along the path) of a kept one (a trajectory sampled
    finely in time holds many more samples than its joint travel needs)."""
    if path.shape[0] < 3:
        return path
    steps = _step_sizes(np.diff(path, axis=0), resolution, weights)
    travel = np.concatenate(([0.0], np.cumsum(steps)))
    last = path.shape[0] - 1
    keep = [0]
    while keep[-1] < last:
        reach = int(np.searchsorted(travel, travel[keep[-1]] + 1.0, side="right")) - 1
        keep.append(min(last, max(reach, keep[-1] + 1)))
    return path[keep]


def _coarse_first(n: int) -> NDArray[np.int64]:
    """Indices 0 … n−1 coarse to fine: both ends, then every 2^k-th index for falling k
    (a van der Corput order: each pass halves the largest gap between checked samples)."""
    index = np.arange(n, dtype=np.int64)
    if n < 3:
        return index
    inner = index[1:-1]
    level = np.zeros(inner.size, dtype=np.int64)  # trailing zeros of each inner index
    rest = inner.copy()
    while np.any(even := (rest % 2 == 0)):
        level += even
        rest = np.where(even, rest // 2, 1)
    order = inner[np.argsort(-level, kind="stable")]
    return np.concatenate(([0, n - 1], order))


def _densify(path: FloatArray, resolution: float, weights: FloatArray | None = None) -> FloatArray:
    """``path`` with samples added so consecutive samples differ by ≤ ``resolution`` [rad]
    (with ``weights``: by a weighted step ≤ 1, see :func:`_step_sizes`)."""
    if path.shape[0] < 2:
        return path
    delta = np.diff(path, axis=0)
    steps = np.maximum(1, np.ceil(_step_sizes(delta, resolution, weights) - 1e-9)).astype(int)
    segment = np.repeat(np.arange(steps.size), steps)
    # k / steps for k = 1 … steps within each segment
    first = np.concatenate(([0], np.cumsum(steps)[:-1]))
    fraction = (np.arange(segment.size) - first[segment] + 1) / steps[segment]
    added = path[segment] + delta[segment] * fraction[:, None]
    return np.vstack((path[:1], added))


def _place(client: int, uid: int, pose: Matrix) -> None:
    pybullet.resetBasePositionAndOrientation(
        uid, pose[:3, 3].tolist(), quaternion_xyzw(pose).tolist(), physicsClientId=client
    )


def _describe(rules: AllowedContacts) -> str:
    def fmt(pairs: frozenset[frozenset[str]]) -> str:
        return ", ".join("–".join(sorted(p)) for p in sorted(pairs, key=sorted)) or "none"

    return (
        f"always: {fmt(rules.always)}; near start: {fmt(rules.near_start)}; "
        f"near end: {fmt(rules.near_end)}"
    )


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence PyBullet's C-level prints (URDF warnings) on stdout while loading."""
    sys.stdout.flush()
    stdout = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(stdout, 1)
            os.close(stdout)


def _connect() -> int:
    with _quiet():
        return int(pybullet.connect(pybullet.DIRECT))

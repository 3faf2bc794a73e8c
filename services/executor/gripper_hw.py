"""Gripper hardware in PyBullet, at the level a real arm driver exposes it.

- :class:`Vacuum` ("sticky fingers"): while enabled and empty it attaches the nearest movable
  model whose surface is within ``attach_distance`` of the cup face centre (the hardware link's
  origin), if its mass is within capacity, with a fixed constraint. It holds what it caught until
  disabled (or until the world moves or deletes that model). No seal is modelled: contact at the
  face centre is enough, the cup may overhang the object.
- :class:`Fingers` (parallel jaw): a commanded gap [m] with a force cap [N] per finger. PyBullet
  ignores ``<mimic>``: gear constraints couple every finger joint to the first one (as the real
  gripper's single motor does), and each joint is position-controlled toward its mapped target at
  the hardware's speed. Without the coupling two equal opposing forces leave the pair free to
  drift sideways, and a held block slides along the closing axis. ``stalled`` means the fingers
  stopped on something before reaching the target. While they open, the pads are frictionless
  (until they arrive or are commanded again): a pad that moves away from what it held no longer
  touches it, but PyBullet keeps the contact's friction anchor for a few steps, and a pad
  opening off a block that rested on the table dragged it along by up to 6.5 mm (3 of 30
  random drop-offs traced stage by stage; none of 53 since). When they start opening, the pads'
  cached contact points are dropped (some kept the normals of earlier hand poses). Once the
  closing fingers stall on an object, the motor holds it with the hardware's ``holding_force``
  (Rethink's electric gripper has one): a full squeeze on a light object left a solver residue
  that turned it in the fingers (docs/robots.md).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from robots.spec import FingersHardware, VacuumHardware
from schemas.sim import FingersState, VacuumState
from services.executor.bullet import pybullet
from services.executor.robot_body import RobotBody

#: Radius [m] of the probe sphere used to measure distances from the cup face centre.
_PROBE_RADIUS = 1e-4
#: Gravity [m/s^2] used to size the vacuum's holding force.
_G = 9.81


class Vacuum:
    """A virtual vacuum cup on ``hardware.link``."""

    def __init__(self, client: Any, robot: RobotBody, hardware: VacuumHardware) -> None:
        p = pybullet()
        self.client = client
        self.robot = robot
        self.hardware = hardware
        self.link = robot.link(hardware.link)
        self.cup_links = robot.rigid_group(self.link)
        self._probe = client.createCollisionShape(p.GEOM_SPHERE, radius=_PROBE_RADIUS)
        self.enabled = False
        self.holding = ""
        self.note = ""
        self._held_body = -1
        self._constraint = -1

    def state(self) -> VacuumState:
        """Whether suction is on and which model it holds (``""``: none)."""
        return VacuumState(enabled=self.enabled, holding=self.holding)

    def set_enabled(self, enable: bool, models: Mapping[str, int]) -> VacuumState:
        """Switch suction; on enable, try to attach at once. ``models``: movable name → body."""
        if not enable:
            self.release()
            self.enabled = False
            self.note = "vacuum off"
            return self.state()
        self.enabled = True
        self.update(models)
        return self.state()

    def update(self, models: Mapping[str, int]) -> None:
        """While enabled and empty, attach a model at the cup face (called every physics step)."""
        if not self.enabled or self.holding:
            return
        face = self.robot.frame_pose(self.hardware.link)[0]
        nearest: tuple[float, str, int] | None = None
        for name, body in models.items():
            points = self.client.getClosestPoints(
                bodyA=-1,
                bodyB=body,
                distance=self.hardware.attach_distance,
                collisionShapeA=self._probe,
                collisionShapePositionA=face,
            )
            if points:
                distance = min(pt[8] for pt in points) + _PROBE_RADIUS
                if nearest is None or distance < nearest[0]:
                    nearest = (distance, name, body)
        if nearest is None:
            self.note = "nothing within reach of the cup"
            return
        distance, name, body = nearest
        mass = float(self.client.getDynamicsInfo(body, -1)[0])
        if mass > self.hardware.capacity:
            self.note = (
                f"{name} ({mass:g} kg) is over the vacuum's {self.hardware.capacity:g} kg capacity"
            )
            return
        self._attach(name, body)
        self.note = f"holding {name} ({mass:g} kg, caught {distance * 1000:.1f} mm from the face)"

    def _attach(self, name: str, body: int) -> None:
        p = pybullet()
        c = self.client
        parent_position, parent_orientation = self.robot.link_com(self.link)
        child_position, child_orientation = c.getBasePositionAndOrientation(body)
        inv_position, inv_orientation = c.invertTransform(parent_position, parent_orientation)
        rel_position, rel_orientation = c.multiplyTransforms(
            inv_position, inv_orientation, child_position, child_orientation
        )
        self._constraint = c.createConstraint(
            self.robot.body,
            self.link,
            body,
            -1,
            p.JOINT_FIXED,
            [0.0, 0.0, 0.0],
            parentFramePosition=rel_position,
            childFramePosition=[0.0, 0.0, 0.0],
            parentFrameOrientation=rel_orientation,
            childFrameOrientation=[0.0, 0.0, 0.0, 1.0],
        )
        c.changeConstraint(self._constraint, maxForce=20.0 * _G * self.hardware.capacity)
        for link in self.cup_links:  # the object rests on the cup: no fight with the contact
            c.setCollisionFilterPair(self.robot.body, body, link, -1, 0)
        self.holding = name
        self._held_body = body

    def release(self) -> str:
        """Let go of the held model, if any; returns its name (``""``: none)."""
        name = self.holding
        if self._constraint >= 0:
            self.client.removeConstraint(self._constraint)
            for link in self.cup_links:
                self.client.setCollisionFilterPair(self.robot.body, self._held_body, link, -1, 1)
        self._constraint = -1
        self._held_body = -1
        self.holding = ""
        return name

    def forget(self, body: int) -> None:
        """The world moves or deletes ``body``: let go of it if held."""
        if body == self._held_body:
            self.release()
            self.note = "the held model was moved or deleted"


class Fingers:
    """Parallel-jaw fingers driven through the mapped finger joints."""

    #: Gap speed [m/s] under which the fingers count as stopped.
    STOP_SPEED = 0.002
    #: Distance [m] from the target within which the fingers count as arrived.
    ARRIVED = 0.001
    #: Time [s] after a command before a stop can count as a stall.
    SETTLE_TIME = 0.05
    #: Gap change [m] after which latched fingers count as no longer stalled (object lost).
    STALL_SLIP = 0.002
    #: How long the fingers must stay still, short of their target, to count as stalled [s]
    #: (opening, pads squeezed on a box may cling for a few steps before they move).
    STALL_TIME = 0.1

    def __init__(self, client: Any, robot: RobotBody, hardware: FingersHardware) -> None:
        self.client = client
        self.robot = robot
        self.hardware = hardware
        self.joints = robot.gripper_joints
        self._multipliers = np.array(hardware.multipliers, dtype=float)
        self._offsets = np.array(hardware.offsets, dtype=float)
        self._joint_list = list(self.joints)
        self._multiplier_list = [float(m) for m in hardware.multipliers]
        self._offset_list = [float(o) for o in hardware.offsets]
        self.target = hardware.max_gap
        self.max_effort = hardware.max_effort
        self.stalled = False
        self.moving = False
        self._holding = False
        self._since_command = 0.0
        self._stall_gap = hardware.max_gap
        self._still_for = 0.0
        self._couple()
        self.pad_links = sorted({link for j in self.joints for link in robot.descendants(j)})
        self._slippery = False
        for link in self.pad_links:
            client.changeDynamics(robot.body, link, frictionAnchor=1, **self._friction())

    def _couple(self) -> None:
        """Gear constraints q_0 + r·q_j = o_0 + r·o_j, r = −m_0 / m_j (PyBullet's convention)."""
        p = pybullet()
        first, m0, o0 = self.joints[0], self._multipliers[0], self._offsets[0]
        for joint, m, o in zip(
            self.joints[1:], self._multipliers[1:], self._offsets[1:], strict=True
        ):
            ratio = float(-m0 / m)
            gear = self.client.createConstraint(
                self.robot.body,
                first,
                self.robot.body,
                joint,
                p.JOINT_GEAR,
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0],
                [0.0, 0.0, 0.0],
            )
            self.client.changeConstraint(
                gear,
                gearRatio=ratio,
                erp=0.2,
                relativePositionTarget=float(o0 + ratio * o),
                maxForce=10.0 * self.hardware.max_effort,
            )

    def _friction(self) -> dict[str, float]:
        """The pads' friction coefficients now: the hardware's, or none while slippery."""
        hw, off = self.hardware, self._slippery
        return {
            "lateralFriction": 0.0 if off else hw.friction,
            "spinningFriction": 0.0 if off else hw.spinning_friction,
            "rollingFriction": 0.0 if off else hw.rolling_friction,
        }

    def _drop_pad_contacts(self) -> None:
        """Forget the contact points cached between the pads and what they touch (the pairs off
        for one collision pass, no time step): a held block turns with the hand, but Bullet
        updates a cached point's normal only when a new point lands on it, so some keep the
        normal of an older hand pose (seen up to 120° off), and a pad opening off the block
        pushed it along that stale normal by up to 6 mm."""
        c, body = self.client, self.robot.body
        touching = {
            (pad, point[2], point[4])
            for pad in self.pad_links
            for point in c.getContactPoints(bodyA=body, linkIndexA=pad)
            if point[2] != body
        }
        for pad, other, link in touching:
            c.setCollisionFilterPair(body, other, pad, link, 0)
        c.performCollisionDetection()
        for pad, other, link in touching:
            c.setCollisionFilterPair(body, other, pad, link, 1)

    def _set_slippery(self, slippery: bool) -> None:
        """Pads without friction (lateral, torsional, rolling) or with the hardware's."""
        if slippery == self._slippery:
            return
        self._slippery = slippery
        for link in self.pad_links:
            self.client.changeDynamics(self.robot.body, link, **self._friction())

    def joint_targets(self, gap: float) -> list[float]:
        """Finger joint positions [m] for a pad gap [m]."""
        return (self._multipliers * gap + self._offsets).tolist()

    def gap(self) -> float:
        """Current gap between the pads [m] (exact for asymmetric fingers too)."""
        return self.gap_and_speed()[0]

    def gap_and_speed(self, states: Sequence[Sequence[Any]] | None = None) -> tuple[float, float]:
        """Gap [m] and gap rate [m/s] (positive: opening) from one joint-state read (``states``:
        PyBullet's of the finger joints, read by the caller), in plain floats (this runs every
        physics step: a numpy round trip for two joints cost more than the read)."""
        if states is None:
            states = self.client.getJointStates(self.robot.body, self._joint_list)
        gap = speed = 0.0
        for s, o, m in zip(states, self._offset_list, self._multiplier_list, strict=True):
            gap += (s[0] - o) / m
            speed += s[1] / m
        n = len(states)
        return gap / n, speed / n

    def state(self) -> FingersState:
        """Gap [m], whether stalled on something, target [m] and whether still moving."""
        return FingersState(
            position=self.gap(), stalled=self.stalled, target=self.target, moving=self.moving
        )

    def command(self, gap: float, max_effort: float) -> FingersState:
        """Move toward ``gap`` [m] (clamped to the hardware's range) pushing at most
        ``max_effort`` [N] per finger."""
        opening = gap > self.gap() + self.ARRIVED
        if opening:
            self._drop_pad_contacts()
        self._set_slippery(opening)
        self.target = float(np.clip(gap, self.hardware.min_gap, self.hardware.max_gap))
        self.max_effort = float(max_effort)
        self._since_command = 0.0
        self._still_for = 0.0
        self.stalled = False
        self._holding = False
        self._stall_gap = self.gap()
        self.moving = abs(self.gap() - self.target) > self.ARRIVED
        self.apply()
        return self.state()

    def force(self) -> float:
        """What the motor pushes with per finger now [N]: the commanded force, or the hardware's
        holding force while the closing fingers hold an object."""
        holding = self.hardware.holding_force
        if self._holding and holding is not None:
            return min(self.max_effort, holding)
        return self.max_effort

    def apply(self) -> None:
        """Send the motor commands (at a command, and when the fingers start or stop holding)."""
        p = pybullet()
        force = self.force()
        speed = self.hardware.speed * np.abs(self._multipliers)
        for joint, target, v_max in zip(
            self.joints, self.joint_targets(self.target), speed, strict=True
        ):
            self.client.setJointMotorControl2(
                self.robot.body,
                joint,
                p.POSITION_CONTROL,
                targetPosition=target,
                force=force,
                maxVelocity=float(v_max),
            )

    def update(self, dt: float, states: Sequence[Sequence[Any]] | None = None) -> None:
        """Refresh ``moving`` / ``stalled`` after a physics step of ``dt`` [s] (``states``: the
        finger joints' PyBullet states now, if the caller has read them)."""
        self._since_command += dt
        gap, gap_speed = self.gap_and_speed(states)
        arrived = abs(gap - self.target) <= self.ARRIVED
        still = abs(gap_speed) < self.STOP_SPEED
        self._still_for = self._still_for + dt if still else 0.0
        if self.stalled:
            # Latched: the object stays held while the gap keeps within STALL_SLIP of where the
            # fingers stopped (a squeezed box makes them quiver); it slipped out if they close on.
            if arrived or abs(gap - self._stall_gap) > self.STALL_SLIP:
                self.stalled = False
        elif (
            not arrived
            and self._still_for >= self.STALL_TIME
            and self._since_command >= self.SETTLE_TIME
        ):
            self.stalled = True
            self._stall_gap = gap
        holding = self.stalled and self.target < gap  # stopped on something while closing
        if holding != self._holding:
            self._holding = holding
            self.apply()
        self.moving = not arrived and not self.stalled
        if arrived:
            self._set_slippery(False)

    def open_now(self) -> None:
        """Put the fingers fully open at once (world reset)."""
        self.robot.reset_joints(self.joints, self.joint_targets(self.hardware.max_gap))
        self.command(self.hardware.max_gap, self.hardware.max_effort)
        self.moving = False

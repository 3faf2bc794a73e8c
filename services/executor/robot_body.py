"""The robot in PyBullet: its derived URDF loaded with a fixed base, joint and link indices, arm
limits, motor commands and joint measurements.

Loading choices (PyBullet defaults that would be wrong here):

- ``URDF_USE_INERTIA_FROM_FILE``: the URDF's inertias, not ones guessed from collision shapes.
- ``URDF_USE_IMPLICIT_CYLINDER``: URDF cylinders stay exact cylinders (the default tessellates
  them, which shrinks Baxter's finger pads by 1 mm and the UR10's cup rim).
- PyBullet gives a link without ``<inertial>`` a mass of 1 kg; such links (frames like
  ``generic_gripper_frame``) get :data:`FRAME_LINK_MASS` instead, so they do not load the wrist.
- The executor loads the simulator's model (:func:`robots.urdf.simulation_model`): joints that
  nothing drives fixed, rigidly joined links merged. A merged link's name still names its frame
  (:meth:`RobotBody.link`, :meth:`RobotBody.frame_pose`). A URDF with a movable joint outside
  the arm and the gripper is refused: nothing would hold it.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from robots.rigid_merge import FRAME_LINK_INERTIA, FRAME_LINK_MASS, FrameInLink
from robots.spec import RobotSpec
from services.executor.bullet import Quat, Vec3, pybullet, quat, quiet_stdout, vec3
from services.executor.errors import ExecutorError
from services.executor.timed_trajectory import ArmLimits, FloatArray


class RobotBody:
    """The loaded robot: body id, indices by name, arm limits and motor commands."""

    def __init__(
        self,
        client: Any,
        spec: RobotSpec,
        urdf: Path,
        merged_frames: dict[str, FrameInLink] | None = None,
    ) -> None:
        p = pybullet()
        self.client = client
        self.spec = spec
        #: URDF links merged into others (:func:`robots.rigid_merge.merge_rigid_links`): where
        #: each one's frame is.
        self.merged_frames = merged_frames or {}
        base_orientation = client.getQuaternionFromEuler(spec.base.rpy)
        with quiet_stdout():
            self.body: int = client.loadURDF(
                str(urdf),
                spec.base.xyz,
                base_orientation,
                useFixedBase=True,
                flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER,
            )
        self.root_link: str = client.getBodyInfo(self.body)[0].decode()
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {self.root_link: -1}
        self._parent: dict[int, int] = {}
        self._fixed: set[int] = set()
        movable: list[int] = []
        for j in range(client.getNumJoints(self.body)):
            info = client.getJointInfo(self.body, j)
            self.joint_index[info[1].decode()] = j
            self.link_index[info[12].decode()] = j
            self._parent[j] = info[16]
            if info[2] == p.JOINT_FIXED:
                self._fixed.add(j)
            else:
                movable.append(j)
        self.arm_joints = [self._joint(name) for name in spec.arm.joints]
        infos = [client.getJointInfo(self.body, j) for j in self.arm_joints]
        self.limits = ArmLimits(
            joints=tuple(spec.arm.joints),
            lower=np.array([i[8] for i in infos], dtype=float),
            upper=np.array([i[9] for i in infos], dtype=float),
            velocity=np.array(spec.arm.velocity_limits, dtype=float),
        )
        self.motor_forces = np.array(spec.arm.motor_forces, dtype=float)
        self._motor_force_list = self.motor_forces.tolist()  # (built once: set every step)
        self._position_control = p.POSITION_CONTROL
        self.velocity_limits = np.array(spec.arm.velocity_limits, dtype=float)
        self.acceleration_limits = np.array(spec.arm.acceleration_limits, dtype=float)
        self.jerk_limits = np.array(spec.arm.jerk_limits, dtype=float)
        hardware = spec.gripper_hardware
        self.gripper_joints = [self._joint(n) for n in getattr(hardware, "joints", [])]
        driven = set(self.arm_joints) | set(self.gripper_joints)
        free = [j for j in movable if j not in driven]
        if free:  # nothing would hold them: not the simulator's model of this robot
            raise ExecutorError(
                f"{spec.name}: {urdf} has movable joints that nothing drives "
                f"({', '.join(client.getJointInfo(self.body, j)[1].decode() for j in free)}); "
                "load robots.urdf.simulation_model, which fixes them"
            )
        self._lighten_frame_links(urdf)

    def _joint(self, name: str) -> int:
        if name not in self.joint_index:
            raise ExecutorError(
                f"{self.spec.name}: joint {name!r} is not in the URDF; joints: "
                f"{', '.join(self.joint_index)}"
            )
        return self.joint_index[name]

    def link(self, name: str) -> int:
        """PyBullet link index of URDF link ``name`` (−1: the root link); for a link merged
        into another, the index of the link it is part of."""
        merged = self.merged_frames.get(name)
        if merged is not None:
            return self.link_index[merged.link]
        if name not in self.link_index:
            raise ExecutorError(
                f"{self.spec.name}: link {name!r} is not in the URDF; links: "
                f"{', '.join(sorted([*self.link_index, *self.merged_frames]))}"
            )
        return self.link_index[name]

    def frame_pose(self, name: str) -> tuple[Vec3, Quat]:
        """World pose of URDF link ``name``'s frame (merged into another link or not)."""
        merged = self.merged_frames.get(name)
        if merged is None:
            return self.link_frame(self.link(name))
        frame = self.link_frame(self.link_index[merged.link])
        position, orientation = self.client.multiplyTransforms(
            frame[0], frame[1], merged.xyz, merged.quaternion
        )
        return vec3(position), quat(orientation)

    def _lighten_frame_links(self, urdf: Path) -> None:
        root = ET.parse(urdf).getroot()
        for element in root.iter("link"):
            name = element.get("name", "")
            index = self.link_index.get(name, -1)
            if element.find("inertial") is None and index >= 0:
                self.client.changeDynamics(
                    self.body,
                    index,
                    mass=FRAME_LINK_MASS,
                    localInertiaDiagonal=[FRAME_LINK_INERTIA] * 3,
                )

    def rigid_group(self, link: int) -> list[int]:
        """``link`` and every link joined to it through fixed joints only."""
        neighbours: dict[int, set[int]] = {}
        for child in self._fixed:
            parent = self._parent[child]
            neighbours.setdefault(child, set()).add(parent)
            neighbours.setdefault(parent, set()).add(child)
        group, todo = {link}, [link]
        while todo:
            for other in neighbours.get(todo.pop(), set()):
                if other not in group:
                    group.add(other)
                    todo.append(other)
        return sorted(group)

    def descendants(self, link: int) -> list[int]:
        """``link`` and every link below it in the kinematic tree."""
        found = [link]
        for child, parent in sorted(self._parent.items()):
            if parent in found:
                found.append(child)
        return found

    def link_frame(self, link: int) -> tuple[Vec3, Quat]:
        """World pose of URDF link ``link``'s frame (not its centre of mass)."""
        if link < 0:
            return self.base_frame()
        state = self.client.getLinkState(self.body, link, computeForwardKinematics=True)
        return vec3(state[4]), quat(state[5])

    def link_com(self, link: int) -> tuple[Vec3, Quat]:
        """World pose of link ``link``'s centre-of-mass frame (the frame constraints use)."""
        if link < 0:
            position, orientation = self.client.getBasePositionAndOrientation(self.body)
            return vec3(position), quat(orientation)
        state = self.client.getLinkState(self.body, link, computeForwardKinematics=True)
        return vec3(state[0]), quat(state[1])

    def base_frame(self) -> tuple[Vec3, Quat]:
        """World pose of the root link's frame (PyBullet reports the base's centre of mass)."""
        com_position, com_orientation = self.client.getBasePositionAndOrientation(self.body)
        local_position, local_orientation = self.client.getDynamicsInfo(self.body, -1)[3:5]
        inv_position, inv_orientation = self.client.invertTransform(
            local_position, local_orientation
        )
        position, orientation = self.client.multiplyTransforms(
            com_position, com_orientation, inv_position, inv_orientation
        )
        return vec3(position), quat(orientation)

    def measure(self, joints: Sequence[int]) -> tuple[FloatArray, FloatArray]:
        """Positions [rad or m] and velocities of ``joints``."""
        states = self.client.getJointStates(self.body, list(joints))
        return (
            np.array([s[0] for s in states], dtype=float),
            np.array([s[1] for s in states], dtype=float),
        )

    def measure_arm(self) -> tuple[FloatArray, FloatArray]:
        """Arm joint positions [rad] and velocities [rad/s], in ``spec.arm.joints`` order."""
        return self.measure(self.arm_joints)

    def command_arm(self, positions: list[float], velocities: list[float]) -> None:
        """Position control of the arm toward ``positions`` [rad] at ``velocities`` [rad/s]
        (plain lists, as PyBullet takes them: the simulation loop sends one every step)."""
        self.client.setJointMotorControlArray(
            self.body,
            self.arm_joints,
            self._position_control,
            targetPositions=positions,
            targetVelocities=velocities,
            forces=self._motor_force_list,
        )

    def reset_joints(self, joints: Sequence[int], positions: Sequence[float] | FloatArray) -> None:
        """Put ``joints`` at ``positions`` at once, at rest (no dynamics)."""
        for joint, value in zip(joints, positions, strict=True):
            self.client.resetJointState(self.body, joint, float(value), 0.0)

    def reset_arm(self, positions: FloatArray) -> None:
        """Put the arm at ``positions`` [rad] at rest and hold it there."""
        self.reset_joints(self.arm_joints, positions)
        self.command_arm(positions.tolist(), [0.0] * len(positions))

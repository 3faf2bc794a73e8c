"""The simulated world of the executor: one PyBullet client with the robot, the world file's
models and the gripper hardware, stepped at the physics rate.

Load order is fixed (so body ids are reproducible): the robot (derived URDF, fixed base at the
spec's ``base`` pose, arm at its waiting pose, fingers open), then the world file's models in file
order (``table``, ``toy_block``), then the floor plane (not a model).

Models are named: the robot by its robot name (e.g. ``"ur10"``), the others by their world-file
or spawn names. Policies:

- The robot can be read (its base pose) but not moved or deleted (:class:`ProtectedModelError`):
  its base pose is robot data that the frames service serves too.
- Any other model can be moved, deleted and spawned. Moving or deleting the model the vacuum holds
  lets go of it first. A spawn that would sink more than 1 mm into another body (the robot and
  the floor included) is refused; touching is allowed.
- :meth:`SimWorld.reset` restores the world as loaded: world-file models come back at their first
  poses (re-created if deleted), spawned models stay and go back to their spawn poses, a running
  trajectory ends ABORTED, the arm is put at its waiting pose, the vacuum is off and the fingers
  open. Simulated time keeps running (it is the fleet's clock and never goes back).

Threading: every public method takes one re-entrant lock (:attr:`SimWorld.lock`, a
:class:`~services.executor.fair_lock.FairLock`), so a service may call queries from its query
threads while one simulation thread calls :meth:`SimWorld.step` in a loop. :meth:`SimWorld.step`
takes the lock for each physics step and the lock goes to the threads in the order they asked for
it, so a query waits for at most the step under way (and the queries queued before it), whatever
``n`` is. Rate control (real time or faster) is the
caller's: :attr:`SimWorld.dt` is the step [s], :attr:`SimWorld.sim_time` the simulated clock [s].
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import msgspec
import numpy as np

from objectgrabber import transforms as tf
from objectgrabber.frame_tree import FrameTree
from robots.spec import FingersHardware, RobotSpec, VacuumHardware, load_robot
from robots.urdf import simulation_model
from robots.world_file import (
    ModelPose,
    ModelSpec,
    ShapeSpec,
    WorldFileError,
    WorldSpec,
    load_world,
    part_names,
)
from schemas.camera import OPTICAL_FRAME, CameraInfo, DepthImage, ImageHeader
from schemas.geometry import Header, Pose, PoseStamped
from schemas.sim import (
    MAX_SPAWN_PENETRATION,
    FingersState,
    HardwareState,
    ModelPart,
    VacuumState,
)
from schemas.trajectory import JointState, JointTrajectory
from services.executor import render
from services.executor.bullet import (
    Quat,
    Vec3,
    connect,
    from_bullet,
    pybullet,
    quat,
    quiet_stdout,
    to_bullet,
)
from services.executor.depth_camera import Capture, DepthCamera
from services.executor.errors import (
    ArmBusyError,
    InvalidModelError,
    ModelExistsError,
    ModelOverlapError,
    NoCameraError,
    NoSuchHardwareError,
    ProtectedModelError,
    UnknownModelError,
)
from services.executor.fair_lock import FairLock
from services.executor.gripper_hw import Fingers, Vacuum
from services.executor.robot_body import RobotBody
from services.executor.timed_trajectory import validate_trajectory
from services.executor.trajectory_follower import Tolerances, TrajectoryExecution

DEFAULT_COLOR = (0.8, 0.3, 0.2, 1.0)


@dataclass
class _Model:
    """A model in the world: its description, body id and first pose."""

    spec: ModelSpec
    body: int
    first_pose: tuple[Vec3, Quat]
    from_world_file: bool


class SimWorld:
    """The PyBullet world of one robot (see the module docstring for policies and threading)."""

    def __init__(
        self,
        robot: str,
        world: str | Path = "cafe_table",
        gui: bool = False,
        tolerances: Tolerances | None = None,
        fleet: str = "",
    ) -> None:
        self.lock = FairLock()
        self.spec: RobotSpec = load_robot(robot)
        self.world: WorldSpec = load_world(world)
        self.tolerances = tolerances or Tolerances()
        camera = self.world.camera
        self.camera = None if camera is None else DepthCamera(camera, fleet or robot)
        self.dt = 1.0 / self.world.physics.rate
        self._steps = 0
        self._revision = 0
        #: Set at every change from outside (see :attr:`revision`): wakes a resting loop.
        self.changed = threading.Event()
        if robot in {m.name for m in self.world.models}:
            raise WorldFileError(
                f"world {self.world.name!r} has a model named {robot!r}, the robot's name; "
                "rename the model"
            )
        self._waiting = np.array(self.spec.arm.waiting_pose, dtype=float)
        #: The arm's motor command (positions [rad], velocities [rad/s]) as sent last.
        self._q_cmd: list[float] = self._waiting.tolist()
        self._v_cmd: list[float] = [0.0] * len(self._q_cmd)
        #: The joint states read last (arm, then gripper joints: one read serves the tracking
        #: check, the fingers and the publication) and the (step, revision) they were read at.
        self._states: Sequence[Sequence[Any]] = ()
        self._states_at = (-1, -1)
        self._models: dict[str, _Model] = {}
        #: Collision and visual shapes by their description: PyBullet never frees a shape (its
        #: removeCollisionShape refuses one a removed body used), so a model spawned again
        #: with the same shapes reuses them (≈ 1 KB kept per spawn instead of ≈ 5 KB).
        self._shapes: dict[bytes, tuple[int, int]] = {}
        self._execution: TrajectoryExecution | None = None
        self.client: Any = connect(gui)
        try:
            self._load(robot)
        except BaseException:
            self.client.disconnect()
            raise

    def _load(self, robot: str) -> None:
        """Robot, then the world file's models in order, then the floor."""
        p = pybullet()
        c = self.client
        c.setGravity(*self.world.physics.gravity)
        c.setTimeStep(self.dt)
        c.setPhysicsEngineParameter(
            contactBreakingThreshold=self.world.physics.contact_breaking_threshold
        )
        simulated = simulation_model(robot)
        urdf = simulated.urdf
        self.robot = RobotBody(c, self.spec, urdf, simulated.frames)
        self._read_joints = self.robot.arm_joints + self.robot.gripper_joints
        self._arm_range = range(len(self.robot.arm_joints))
        #: PyBullet's joint read with this world's client as a positional argument (the
        #: tracking check's read: 3.1 instead of 3.8 µs through the bound client function).
        self._get_joint_states: Callable[..., Any] = pybullet().getJointStates
        self._client_id: int = self.client.client_id
        #: :meth:`_arm_positions` bound once (the trajectory's advance gets it every step).
        self._measure_arm = self._arm_positions
        if self.spec.render.link_color is not None:
            render.colour_plain_links(
                c, self.robot.body, self.robot.link_index, urdf, self.spec.render.link_color
            )
        self.robot.reset_arm(self._waiting)
        hardware = self.spec.gripper_hardware
        self.vacuum = (
            Vacuum(c, self.robot, hardware) if isinstance(hardware, VacuumHardware) else None
        )
        self.fingers = (
            Fingers(c, self.robot, hardware) if isinstance(hardware, FingersHardware) else None
        )
        if self.fingers is not None:
            self.fingers.open_now()
        for model in self.world.models:
            self._models[model.name] = self._create(model, from_world_file=True)
        if self.world.physics.ground:
            self._add_ground(p)

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        """Disconnect the PyBullet client."""
        with self.lock:
            if self.client is not None:
                self.client.disconnect()
                self.client = None

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def robot_name(self) -> str:
        """The robot's name (also its model name)."""
        return self.spec.name

    @property
    def sim_time(self) -> float:
        """Simulated time since load [s]."""
        return self._steps * self.dt

    # ------------------------------------------------------------------ stepping
    def step(self, n: int = 1, between: Callable[[], None] | None = None) -> float:
        """Advance the physics by ``n`` steps of :attr:`dt`; returns :attr:`sim_time` [s].

        A query waiting for the lock gets it between two steps (:meth:`FairLock.hand_over`);
        ``between`` is called after each step, with the lock held (queued queries, say)."""
        lock, step_once = self.lock, self._step_once  # (bound once a chunk, not per step)
        with lock:
            # The usual step inline (a trajectory of every arm joint, no vacuum looking for a
            # model): the same calls as _step_once, with no method lookups per step.
            command, physics = self.robot.command_arm, self.client.stepSimulation
            measure, fingers, arm = self._measure_arm, self.fingers, len(self.robot.arm_joints)
            waiters = lock.waiters
            for k in range(n):
                if k and waiters:
                    lock.hand_over()
                execution, vacuum = self._execution, self.vacuum
                if (
                    execution is not None
                    and execution.all_joints
                    and not execution.done
                    and (vacuum is None or not vacuum.enabled or vacuum.holding)
                ):
                    self._q_cmd, self._v_cmd = q, v = execution.advance(measure)
                    command(q, v)
                    physics()
                    self._steps += 1
                    if fingers is not None:
                        fingers.update(self.dt, self._joint_states()[arm:])
                else:
                    step_once()
                if between is not None:
                    between()
        return self._steps * self.dt

    def step_until(self, done: Callable[[], bool], max_time: float) -> bool:
        """Step until ``done()`` or ``max_time`` [s, simulated] has passed; True when done."""
        end = self._steps + math.ceil(max_time / self.dt)
        while self._steps < end:
            with self.lock:
                if done():
                    return True
                self._step_once()
        with self.lock:
            return done()

    @property
    def revision(self) -> int:
        """How many changes were made to the world from outside (a model moved, spawned or
        deleted, a reset, a trajectory started or cancelled, a gripper command): a caller that
        found the world at rest compares it to know whether it may still :meth:`coast`."""
        return self._revision

    def coast(self, n: int, revision: int | None = None) -> bool:
        """Advance simulated time by ``n`` steps without computing them, unless the world was
        changed since ``revision`` (then do nothing and return False; None: advance anyway, for
        a caller catching up the time the world spent at rest before a change it just saw).

        For a world the caller found at rest (:meth:`busy` false for a while): nothing moves, so
        a physics step would change nothing but Bullet's solver residue, and skipping it keeps
        an idle simulation from burning a core. Steps resume with the next change."""
        with self.lock:
            if revision is not None and revision != self._revision:
                return False
            self._steps += n
            return True

    def _changed(self) -> None:
        """Note a change from outside (caller holds the lock) and wake a resting loop."""
        self._revision += 1
        self.changed.set()

    def _step_once(self) -> None:
        execution = self._execution
        if execution is not None and not execution.done:
            q, v = execution.advance(self._measure_arm)
            if not execution.all_joints:  # the other joints hold their last command, at rest
                q_cmd, v_cmd = list(self._q_cmd), [0.0] * len(self._v_cmd)
                for i, qi, vi in zip(execution.trajectory.indices.tolist(), q, v, strict=True):
                    q_cmd[i], v_cmd[i] = qi, vi
                q, v = q_cmd, v_cmd
            self._q_cmd, self._v_cmd = q, v
            self.robot.command_arm(q, v)
        self.client.stepSimulation()
        self._steps += 1
        vacuum = self.vacuum
        if vacuum is not None and vacuum.enabled and not vacuum.holding:
            vacuum.update(self._movable())
        if self.fingers is not None:
            self.fingers.update(self.dt, self._joint_states()[len(self.robot.arm_joints) :])

    def _joint_states(self) -> Sequence[Sequence[Any]]:
        """PyBullet's states of the arm joints, then the gripper joints, now: read once per step
        and world revision (caller holds the lock); nothing but a physics step or a change from
        outside (which counts in :attr:`revision`) moves a joint."""
        now = (self._steps, self._revision)
        if self._states_at != now:
            self._states = self._get_joint_states(
                self.robot.body, self._read_joints, self._client_id
            )
            self._states_at = now
        return self._states

    def _arm_positions(self) -> list[float]:
        """Measured arm joint positions [rad] now, from :meth:`_joint_states`."""
        states = self._joint_states()
        return [states[i][0] for i in self._arm_range]

    def busy(self, speed: float = 1e-3) -> bool:
        """Whether anything moves: a trajectory, the fingers, an arm joint or a model faster than
        ``speed`` [m/s or rad/s]."""
        execution = self._execution  # (one read, no lock: a running trajectory is busy, and
        if execution is not None and not execution.done:  # the stepper asks once a chunk)
            return True
        with self.lock:
            if self._execution is not None and not self._execution.done:
                return True
            if self.fingers is not None and self.fingers.moving:
                return True
            arm = self._joint_states()[: len(self.robot.arm_joints)]
            if max(abs(state[1]) for state in arm) > speed:
                return True
            for uid in self._movable().values():
                linear, angular = self.client.getBaseVelocity(uid)
                if max(map(abs, (*linear, *angular))) > speed:
                    return True
            return False

    # ------------------------------------------------------------------ models
    def list_models(self) -> list[str]:
        """Model names: the robot first, then the others in load / spawn order."""
        with self.lock:
            return [self.robot_name, *self._models]

    def get_model_state(self, name: str) -> Pose:
        """Pose of model ``name`` in ``world`` (the robot: its root link's frame)."""
        with self.lock:
            if name == self.robot_name:
                return from_bullet(*self.robot.base_frame())
            body = self._model(name).body
            return from_bullet(*self.client.getBasePositionAndOrientation(body))

    def set_model_state(self, name: str, pose: Pose) -> None:
        """Put model ``name`` at ``pose`` (``world``) at rest. The robot cannot be moved."""
        with self.lock:
            if name == self.robot_name:
                raise ProtectedModelError(
                    f"the robot {name!r} has a fixed base (robots/{name}/robot.toml [base]); "
                    f"movable models: {', '.join(self._models) or '(none)'}"
                )
            model = self._model(name)
            position, orientation = _checked(pose, name)
            self._changed()
            if self.vacuum is not None:
                self.vacuum.forget(model.body)
            self.client.resetBasePositionAndOrientation(model.body, position, orientation)
            self.client.resetBaseVelocity(model.body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])

    def spawn_model(
        self,
        name: str,
        shape: str,
        size: Sequence[float],
        mass: float,
        pose: Pose,
        color: Sequence[float] = DEFAULT_COLOR,
        friction: float = 0.5,
    ) -> None:
        """Add a box (size [x, y, z] m) or cylinder along z (size [diameter, height] m) of
        ``mass`` [kg] (0: static) at ``pose`` in ``world``, with lateral ``friction``."""
        with self.lock:
            if name == self.robot_name or name in self._models:
                raise ModelExistsError(
                    f"a model named {name!r} already exists; models: "
                    f"{', '.join(self.list_models())}"
                )
            if not name:
                raise InvalidModelError("a model needs a non-empty name")
            position, orientation = _checked(pose, name)
            euler = self.client.getEulerFromQuaternion(orientation)
            try:
                spec = msgspec.convert(
                    {
                        "name": name,
                        "mass": mass,
                        "friction": friction,
                        "pose": {"xyz": list(position), "rpy": list(euler)},
                        "shapes": [{"shape": shape, "size": list(size), "color": list(color)}],
                    },
                    ModelSpec,
                )
            except msgspec.ValidationError as exc:
                raise InvalidModelError(f"cannot spawn {name!r}: {exc}") from exc
            self._changed()
            model = self._create(spec, from_world_file=False)
            model.first_pose = (position, orientation)  # exact, not via roll-pitch-yaw
            self.client.resetBasePositionAndOrientation(model.body, position, orientation)
            overlap = self._deepest_contact(model.body)
            if overlap is not None and overlap[0] < -MAX_SPAWN_PENETRATION:
                self.client.removeBody(model.body)
                raise ModelOverlapError(
                    f"cannot spawn {name!r} there: it would sink {-overlap[0] * 1e3:.1f} mm "
                    f"into {overlap[1]!r} (at most {MAX_SPAWN_PENETRATION * 1e3:.0f} mm; "
                    "touching is allowed)"
                )
            self._models[name] = model

    def _deepest_contact(self, body: int) -> tuple[float, str] | None:
        """The deepest contact of ``body`` with any other body: signed distance [m] and the
        other body's name (None: touches nothing)."""
        self.client.performCollisionDetection()
        points = self.client.getContactPoints(bodyA=body)
        if not points:
            return None
        deepest = min(points, key=lambda point: point[8])
        return float(deepest[8]), self._body_name(deepest[2])

    def _body_name(self, uid: int) -> str:
        if uid == self.robot.body:
            return self.robot_name
        if uid == getattr(self, "_ground", None):
            return "ground"
        return next((n for n, m in self._models.items() if m.body == uid), f"body {uid}")

    def robot_contacts(self) -> list[str]:
        """The bodies touching the robot after the last step (names; ``ground`` for the floor)."""
        with self.lock:
            points = self.client.getContactPoints(bodyA=self.robot.body)
            return sorted({self._body_name(point[2]) for point in points if point[8] <= 0.0})

    def model_parts(self) -> list[ModelPart]:
        """The shapes of every model but the robot at their live poses in ``world``: one per
        box / cylinder, named as :func:`~robots.world_file.part_names` says."""
        with self.lock:
            parts: list[ModelPart] = []
            for model in self._models.values():
                position, orientation = self.client.getBasePositionAndOrientation(model.body)
                for part, shape in zip(part_names(model.spec), model.spec.shapes, strict=True):
                    offset = self.client.getQuaternionFromEuler(shape.rpy)
                    p, q = self.client.multiplyTransforms(position, orientation, shape.xyz, offset)
                    parts.append(
                        ModelPart(
                            part,
                            shape.shape,
                            list(shape.size),
                            model.spec.mass,
                            from_bullet(tuple(p), quat(q)),
                        )
                    )
            return parts

    def delete_model(self, name: str) -> None:
        """Remove model ``name`` (any but the robot; :meth:`reset` brings world-file ones back)."""
        with self.lock:
            if name == self.robot_name:
                raise ProtectedModelError(
                    f"the robot {name!r} cannot be deleted; deletable models: "
                    f"{', '.join(self._models) or '(none)'}"
                )
            model = self._model(name)
            self._changed()
            if self.vacuum is not None:
                self.vacuum.forget(model.body)
            self.client.removeBody(model.body)
            del self._models[name]

    def reset(self) -> None:
        """Restore the world as loaded (see the module docstring); time keeps running."""
        with self.lock:
            self._changed()
            if self._execution is not None and not self._execution.done:
                hold = self._waiting[self._execution.trajectory.indices]
                self._execution.abort(
                    "the world was reset while the trajectory was executing", hold
                )
            if self.vacuum is not None:
                self.vacuum.set_enabled(False, {})
            restored = {
                spec.name: self._models.get(spec.name) or self._create(spec, from_world_file=True)
                for spec in self.world.models
            }  # world-file models in file order (re-created if deleted), then spawned ones
            spawned = {n: m for n, m in self._models.items() if not m.from_world_file}
            self._models = restored | spawned
            for model in self._models.values():
                self.client.resetBasePositionAndOrientation(model.body, *model.first_pose)
                self.client.resetBaseVelocity(model.body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
            self._q_cmd = self._waiting.tolist()
            self._v_cmd = [0.0] * len(self._q_cmd)
            self.robot.reset_arm(self._waiting)
            if self.fingers is not None:
                self.fingers.open_now()
            self._states_at = (-1, -1)  # the joints moved: read them again, whatever came between

    def _model(self, name: str) -> _Model:
        if name not in self._models:
            raise UnknownModelError(name, self.list_models())
        return self._models[name]

    def _movable(self) -> dict[str, int]:
        return {name: m.body for name, m in self._models.items() if m.spec.mass > 0.0}

    def _create(self, spec: ModelSpec, from_world_file: bool) -> _Model:
        p = pybullet()
        c = self.client
        collision_kwargs: dict[str, list[Any]] = {
            "shapeTypes": [],
            "halfExtents": [],
            "radii": [],
            "lengths": [],
            "collisionFramePositions": [],
            "collisionFrameOrientations": [],
        }
        visual_kwargs: dict[str, list[Any]] = {
            "shapeTypes": [],
            "halfExtents": [],
            "radii": [],
            "lengths": [],
            "rgbaColors": [],
            "visualFramePositions": [],
            "visualFrameOrientations": [],
        }
        for shape in spec.shapes:
            kind, half, radius, length = _geometry(p, shape)
            orientation = c.getQuaternionFromEuler(shape.rpy)
            for kwargs in (collision_kwargs, visual_kwargs):
                kwargs["shapeTypes"].append(kind)
                kwargs["halfExtents"].append(half)
                kwargs["radii"].append(radius)
                kwargs["lengths"].append(length)
            collision_kwargs["collisionFramePositions"].append(shape.xyz)
            collision_kwargs["collisionFrameOrientations"].append(orientation)
            visual_kwargs["visualFramePositions"].append(shape.xyz)
            visual_kwargs["visualFrameOrientations"].append(orientation)
            visual_kwargs["rgbaColors"].append(list(shape.color))
        described = msgspec.json.encode([collision_kwargs, visual_kwargs])
        if described not in self._shapes:
            self._shapes[described] = (
                c.createCollisionShapeArray(**collision_kwargs),
                c.createVisualShapeArray(**visual_kwargs),
            )
        collision, visual = self._shapes[described]
        position, orientation = _pose_of(c, spec.pose)
        body = c.createMultiBody(
            baseMass=spec.mass,
            baseCollisionShapeIndex=collision,
            baseVisualShapeIndex=visual,
            basePosition=position,
            baseOrientation=orientation,
        )
        # Friction anchors: without them a resting box creeps ~0.05 mm/s across the table.
        c.changeDynamics(
            body,
            -1,
            lateralFriction=spec.friction,
            spinningFriction=spec.spinning_friction,
            frictionAnchor=1,
        )
        return _Model(
            spec=spec,
            body=body,
            first_pose=(position, orientation),
            from_world_file=from_world_file,
        )

    def _add_ground(self, p: Any) -> None:
        c = self.client
        with quiet_stdout():  # "No default visual for URDF_GEOM_PLANE": drawn as a checkerboard
            plane = c.createCollisionShape(p.GEOM_PLANE)
            visual = c.createVisualShape(p.GEOM_PLANE)
            self._ground = c.createMultiBody(0.0, plane, visual, [0.0, 0.0, 0.0])
        for link in self.robot.rigid_group(-1):  # Baxter's pedestal dips under the floor plane
            c.setCollisionFilterPair(self.robot.body, self._ground, link, -1, 0)

    # ------------------------------------------------------------------ arm
    @property
    def arm_joints(self) -> list[str]:
        """The arm's joint names, in command order."""
        return list(self.spec.arm.joints)

    def arm_positions(self) -> list[float]:
        """Measured arm joint positions [rad]."""
        with self.lock:
            return self.robot.measure_arm()[0].tolist()

    def joint_state(self) -> JointState:
        """Arm joints (then finger joints [m], for fingers) with positions and velocities."""
        with self.lock:
            names = self.spec.arm.joints + list(getattr(self.spec.gripper_hardware, "joints", []))
            states = self._joint_states()
            return JointState(
                stamp=self.sim_time,
                name=list(names),
                position=[float(s[0]) for s in states],
                velocity=[float(s[1]) for s in states],
            )

    def link_pose(self, link: str) -> Pose:
        """World pose of robot link ``link``'s frame (e.g. ``"generic_gripper_frame"``)."""
        with self.lock:
            return from_bullet(*self.robot.frame_pose(link))

    @property
    def execution(self) -> TrajectoryExecution | None:
        """The latest trajectory execution (running or finished), if any."""
        return self._execution

    def follow_trajectory(self, trajectory: JointTrajectory) -> TrajectoryExecution:
        """Validate ``trajectory`` against the arm's current state and start it at the next step.

        Raises :class:`InvalidTrajectoryError` (naming joint and point) or :class:`ArmBusyError`.
        """
        with self.lock:
            if self._execution is not None and not self._execution.done:
                raise ArmBusyError("a trajectory is executing; cancel it or wait for its result")
            current = self.robot.measure_arm()[0]
            timed = validate_trajectory(trajectory, self.robot.limits, current)
            self._changed()
            self._execution = TrajectoryExecution(
                timed,
                self.robot.acceleration_limits,
                self.tolerances,
                self.dt,
                self.sim_time,
                self.robot.jerk_limits,
            )
            return self._execution

    def cancel_trajectory(self) -> bool:
        """Stop the running trajectory smoothly (within the acceleration limits); False when
        nothing was running."""
        with self.lock:
            if self._execution is None or self._execution.done:
                return False
            self._changed()
            self._execution.request_cancel()
            return True

    # ------------------------------------------------------------------ gripper hardware
    def set_vacuum(self, enable: bool) -> VacuumState:
        """Switch the vacuum; on enable it attaches a model at the cup face within capacity."""
        with self.lock:
            vacuum = self._vacuum()
            self._changed()
            return vacuum.set_enabled(enable, self._movable())

    def set_fingers(self, position: float, max_effort: float | None = None) -> FingersState:
        """Move the fingers to a gap of ``position`` [m] pushing at most ``max_effort`` [N] per
        finger (default and ceiling: the hardware's limit)."""
        with self.lock:
            fingers = self._fingers()
            self._changed()
            limit = fingers.hardware.max_effort
            effort = limit if max_effort is None else min(max(max_effort, 0.0), limit)
            return fingers.command(position, effort)

    def hardware_state(self) -> HardwareState:
        """What the gripper hardware is doing and holding."""
        with self.lock:
            return HardwareState(
                vacuum=None if self.vacuum is None else self.vacuum.state(),
                fingers=None if self.fingers is None else self.fingers.state(),
            )

    def vacuum_state(self) -> VacuumState:
        """The vacuum's state; :class:`NoSuchHardwareError` on a robot with fingers."""
        with self.lock:
            return self._vacuum().state()

    def fingers_state(self) -> FingersState:
        """The fingers' state; :class:`NoSuchHardwareError` on a robot with a vacuum."""
        with self.lock:
            return self._fingers().state()

    def _vacuum(self) -> Vacuum:
        if self.vacuum is None:
            raise NoSuchHardwareError(
                f"{self.robot_name} has fingers, not a vacuum; use set_fingers / fingers_state"
            )
        return self.vacuum

    def _fingers(self) -> Fingers:
        if self.fingers is None:
            raise NoSuchHardwareError(
                f"{self.robot_name} has a vacuum, not fingers; use set_vacuum / vacuum_state"
            )
        return self.fingers

    # ------------------------------------------------------------------ pictures
    def snapshot(
        self,
        width: int = 640,
        height: int = 480,
        eye: Sequence[float] = (),
        target: Sequence[float] = (),
    ) -> bytes:
        """A PNG of the scene from ``eye`` toward ``target`` [m, world] (empty: a default view)."""
        with self.lock:
            return render.snapshot_png(self.client, width, height, eye, target)

    # ------------------------------------------------------------------ depth camera
    def camera_info(self) -> CameraInfo:
        """The camera model and its optical frame's pose in ``system_ref_frame``."""
        camera = self._camera()
        srf_in_world = FrameTree(self.spec.frames).lookup("world", "system_ref_frame")
        pose = tf.to_pose(tf.inverse(srf_in_world) @ camera.pose)
        spec = camera.spec
        return CameraInfo(
            width=spec.width,
            height=spec.height,
            fx=spec.focal,
            fy=spec.focal,
            cx=camera.cx,
            cy=camera.cy,
            depth_scale=camera.depth_scale,
            min_range=spec.min_range,
            max_range=spec.max_range,
            pose=PoseStamped(pose, Header("system_ref_frame", self.sim_time)),
        )

    def capture_depth(self, with_rgb: bool = False) -> Capture:
        """The camera's depth buffer now (and colours, if asked), rendered under the lock."""
        camera = self._camera()
        with self.lock:
            floor = self._ground if self.world.physics.ground else None
            # the robot and the static models keep their rendered depth while they keep still
            still = [self.robot.body, *(m.body for m in self._models.values() if m.spec.mass == 0)]
            bodies = [self.client.getBodyUniqueId(i) for i in range(self.client.getNumBodies())]
            moving = [b for b in bodies if b not in still and b != floor]
            return camera.capture(self.client, self.sim_time, with_rgb, floor, still, moving)

    def depth_image(self, with_rgb: bool = False) -> DepthImage:
        """A depth image of the world now (rendered under the lock, noise added outside it)."""
        camera = self._camera()
        capture = self.capture_depth(with_rgb)
        depth, png = camera.encode(capture)
        return DepthImage(
            header=ImageHeader(OPTICAL_FRAME, capture.stamp),
            width=camera.spec.width,
            height=camera.spec.height,
            depth=depth,
            rgb_png=png,
        )

    def _camera(self) -> DepthCamera:
        if self.camera is None:
            raise NoCameraError(
                f"world {self.world.name!r} has no [camera]; add one to its world file "
                "(see docs/perception.md)"
            )
        return self.camera


def _geometry(p: Any, shape: ShapeSpec) -> tuple[int, list[float], float, float]:
    """PyBullet shape type, half extents, radius and length of a world-file shape."""
    if shape.shape == "box":
        return p.GEOM_BOX, [s / 2 for s in shape.size], 0.0, 0.0
    diameter, height = shape.size
    return p.GEOM_CYLINDER, [0.0, 0.0, 0.0], diameter / 2, height


def _pose_of(client: Any, pose: ModelPose) -> tuple[Vec3, Quat]:
    position = (pose.xyz[0], pose.xyz[1], pose.xyz[2])
    return position, quat(client.getQuaternionFromEuler(pose.rpy))


def _checked(pose: Pose, name: str) -> tuple[Vec3, Quat]:
    position, orientation = to_bullet(pose)
    if not all(math.isfinite(v) for v in (*position, *orientation)):
        raise InvalidModelError(f"pose for {name!r} has a non-finite value: {pose}")
    return position, orientation

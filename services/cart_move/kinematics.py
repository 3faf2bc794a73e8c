"""Arm kinematics on placo: forward kinematics of the tool and IK with restarts.

One :class:`ArmKinematics` per robot and process (:func:`arm_kinematics` caches it): loading the
derived URDF parses every mesh (UR10 ≈ 0.5 s, Baxter ≈ 2 s). placo adds a floating base; it is
frozen at the spec's base pose. Joints other than the arm's (Baxter's left arm, head and fingers)
stay where :attr:`ArmKinematics.other_joints` puts them and are never moved by IK.

placo's solver is a local differential IK: seeded from nearby joints it converges in a few
iterations (≈ 0.035 ms each); from a cold seed it can stall at a joint limit, so
:meth:`ArmKinematics.ik_solutions` restarts from random seeds and keeps the distinct solutions.
The instance holds mutable solver state: it serialises its calls with a lock.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
import placo
from numpy.typing import NDArray

from objectgrabber.transforms import (
    Matrix,
    from_rpy,
    interpolate,
    position_error,
    rotation_error,
)
from robots.spec import RobotSpec, load_robot
from robots.urdf import derived_urdf
from services.cart_move.errors import JointLimitError, UnreachableError

Joints = NDArray[np.float64]
"""Arm joint positions [rad], in the spec's joint order."""

#: The frame every robot's tool poses refer to (added by the derived URDF).
TOOL_FRAME = "generic_gripper_frame"
#: Forward kinematics results kept (the latest first dropped last).
FK_CACHE = 64
#: IK convergence: position [m] and orientation [rad] error of a solution.
POSITION_TOLERANCE = 1e-6
ROTATION_TOLERANCE = 1e-5
#: A result is accepted as a solution up to these residuals [m], [rad].
_ACCEPT_POSITION = 1e-5
_ACCEPT_ROTATION = 1e-4
#: Largest step of the intermediate IK target per iteration (keeps cold starts stable).
_MAX_STEP_POSITION = 0.15  # [m]
_MAX_STEP_ROTATION = 0.6  # [rad]
#: Two solutions closer than this in every joint are the same solution [rad].
_DISTINCT = 1e-3
#: Posture iterations stop once the joints move less than this per iteration [rad].
_POSTURE_SETTLED = 1e-6
#: Whole turns tried by :meth:`ArmKinematics.shift_toward` (±2 covers a ±2π joint) [rad].
_TURNS = 2.0 * math.pi * np.arange(-2.0, 3.0)
_NO_TURN = 2
#: A start whose error fell by less than this ratio over the window is abandoned.
_STALL_WINDOW = 8
_STALL_RATIO = 0.8


@dataclass(frozen=True)
class IkSolution:
    """One IK solution: joints [rad], weighted distance to the seed [rad], residual errors."""

    q: Joints
    distance: float
    position_error: float
    rotation_error: float


class ArmKinematics:
    """Forward and inverse kinematics of one robot's arm, tool poses in the world frame."""

    def __init__(
        self,
        spec: RobotSpec,
        urdf: Path | None = None,
        tool_frame: str = TOOL_FRAME,
        other_joints: Mapping[str, float] | None = None,
    ) -> None:
        """Load ``urdf`` (default: the spec's derived URDF); ``other_joints`` [rad] default 0."""
        self.spec = spec
        self.urdf = urdf if urdf is not None else derived_urdf(spec.name, visuals=False)
        self._lock = threading.RLock()
        #: The latest forward kinematics, by joints and frame: a plan's start or end is asked
        #: again for its result (0.2 ms each).
        self._fk_cache: OrderedDict[tuple[bytes, str], Matrix] = OrderedDict()
        self.robot = placo.RobotWrapper(str(self.urdf), placo.Flags.ignore_collisions)
        frames = list(self.robot.frame_names())
        if tool_frame not in frames:
            raise UnreachableError(
                f"{spec.name}: tool frame {tool_frame!r} is not in {self.urdf.name}; "
                f"frames ending the chain: {', '.join(f for f in frames if 'gripper' in f)}"
            )
        self.tool_frame = tool_frame
        self.joint_names: tuple[str, ...] = tuple(spec.arm.joints)
        known = set(self.robot.joint_names())
        missing = [j for j in self.joint_names if j not in known]
        if missing:
            raise UnreachableError(
                f"{spec.name}: arm joints {missing} are not in {self.urdf.name}; "
                f"joints: {', '.join(sorted(known))}"
            )
        self.dof = len(self.joint_names)
        self._q_index = np.array([self.robot.get_joint_offset(j) for j in self.joint_names])
        limits = np.array([self.robot.get_joint_limits(j) for j in self.joint_names], dtype=float)
        self.lower: Joints = limits[:, 0].copy()
        self.upper: Joints = limits[:, 1].copy()
        self.weights: Joints = np.asarray(spec.arm.ik_weights, dtype=float)
        self.waiting_pose: Joints = np.asarray(spec.arm.waiting_pose, dtype=float)
        self.T_world_base: Matrix = from_rpy(spec.base.xyz, spec.base.rpy)
        self.robot.set_T_world_fbase(self.T_world_base)
        self.other_joints: dict[str, float] = {
            j: 0.0 for j in self.robot.joint_names() if j not in self.joint_names
        }
        if other_joints:
            unknown = [j for j in other_joints if j not in self.other_joints]
            if unknown:
                raise UnreachableError(
                    f"{spec.name}: unknown non-arm joints {unknown}; "
                    f"known: {', '.join(self.other_joints)}"
                )
            self.other_joints.update(other_joints)
        for joint, value in self.other_joints.items():
            self.robot.set_joint(joint, value)
        self._build_solver()
        self._rng = np.random.default_rng(0)

    def _build_solver(self) -> None:
        solver = placo.KinematicsSolver(self.robot)
        solver.mask_fbase(True)
        for joint in self.other_joints:
            solver.mask_dof(joint)
        solver.enable_joint_limits(True)
        solver.enable_velocity_limits(False)
        self._frame_task = solver.add_frame_task(self.tool_frame, np.eye(4))
        self._frame_task.configure("tool", "hard", 1.0, 1.0)
        self._posture_task = None
        bias = self.spec.arm.posture_bias
        if bias > 0.0:
            task = solver.add_joints_task()
            task.set_joints(dict(zip(self.joint_names, self.waiting_pose.tolist(), strict=True)))
            task.configure("posture", "soft", bias)
            self._posture_task = task
        solver.add_regularization_task(1e-6)
        self._solver = solver
        # Fallback used when the hard task is infeasible (e.g. stalled at a joint limit).
        soft = placo.KinematicsSolver(self.robot)
        soft.mask_fbase(True)
        for joint in self.other_joints:
            soft.mask_dof(joint)
        soft.enable_joint_limits(True)
        soft.enable_velocity_limits(False)
        self._soft_task = soft.add_frame_task(self.tool_frame, np.eye(4))
        self._soft_task.configure("tool", "soft", 1.0, 1.0)
        soft.add_regularization_task(1e-4)
        self._soft_solver = soft

    # ---------------------------------------------------------------- joints

    def _set_arm(self, q: Joints) -> None:
        self.robot.state.q[self._q_index] = q

    def _get_arm(self) -> Joints:
        return np.array(self.robot.state.q[self._q_index], dtype=float)

    def check_joints(self, q: Sequence[float] | Joints, what: str = "joints") -> Joints:
        """``q`` as an array; raise :class:`JointLimitError` if its size or limits are wrong."""
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self.dof,):
            raise JointLimitError(
                f"{what}: expected {self.dof} values for {', '.join(self.joint_names)}, "
                f"got {arr.size}"
            )
        if not np.all(np.isfinite(arr)):
            raise JointLimitError(f"{what}: non-finite joint values {arr.tolist()}")
        bad = np.nonzero((arr < self.lower - 1e-9) | (arr > self.upper + 1e-9))[0]
        if bad.size:
            detail = ", ".join(
                f"{self.joint_names[i]} = {arr[i]:.4f} not in [{self.lower[i]:.4f}, "
                f"{self.upper[i]:.4f}]"
                for i in bad
            )
            raise JointLimitError(f"{what} outside the joint limits: {detail}")
        return arr

    def within_limits(self, q: Joints, tolerance: float = 1e-9) -> bool:
        """Whether every joint of ``q`` [rad] lies within its limits."""
        return bool(np.all(q >= self.lower - tolerance) and np.all(q <= self.upper + tolerance))

    def weighted_distance(self, q_a: Joints, q_b: Joints) -> float:
        """Weighted joint distance (``ik_weights``) between two configurations [rad]."""
        return float(np.sqrt(np.sum(self.weights * (np.asarray(q_a) - np.asarray(q_b)) ** 2)))

    def shift_toward(self, q: Joints, reference: Joints) -> Joints:
        """``q`` with joints moved by multiples of 2π toward ``reference`` where limits allow."""
        candidates = np.asarray(q, dtype=float)[:, None] + _TURNS[None, :]
        valid = (candidates >= self.lower[:, None] - 1e-9) & (
            candidates <= self.upper[:, None] + 1e-9
        )
        valid[:, _NO_TURN] = True  # q itself is always a candidate
        gap = np.where(valid, np.abs(candidates - np.asarray(reference)[:, None]), np.inf)
        best = np.argmin(gap, axis=1)
        return np.asarray(candidates[np.arange(self.dof), best], dtype=float)

    def random_joints(self, rng: np.random.Generator | None = None) -> Joints:
        """A random configuration within the limits (at most ±π per joint) [rad]."""
        generator = rng if rng is not None else self._rng
        low = np.maximum(self.lower, -math.pi)
        high = np.minimum(self.upper, math.pi)
        return np.asarray(generator.uniform(low, high), dtype=float)

    # ------------------------------------------------------------------- FK

    def fk(self, q: Sequence[float] | Joints, frame: str | None = None) -> Matrix:
        """World pose (4×4) of ``frame`` (default the tool frame) at arm joints ``q`` [rad]."""
        arr = np.ascontiguousarray(q, dtype=float)
        key = (arr.tobytes(), frame or self.tool_frame)
        with self._lock:
            cached = self._fk_cache.get(key)
            if cached is None:
                self._set_arm(arr)
                self.robot.update_kinematics()
                cached = np.array(self.robot.get_T_world_frame(key[1]), dtype=float)
                self._fk_cache[key] = cached
                if len(self._fk_cache) > FK_CACHE:
                    self._fk_cache.popitem(last=False)
            return cached.copy()

    # ------------------------------------------------------------------- IK

    def _converge(
        self, target: Matrix, seed: Joints, max_iterations: int
    ) -> tuple[Joints, float, float]:
        """Iterate placo from ``seed`` toward ``target``; return joints and residual errors."""
        self._set_arm(np.clip(seed, self.lower, self.upper))
        self.robot.update_kinematics()
        previous = self._get_arm()
        perr = rerr = math.inf
        history: list[float] = []
        for iteration in range(max_iterations):
            current = np.asarray(self.robot.get_T_world_frame(self.tool_frame))
            perr = position_error(current, target)
            rerr = rotation_error(current, target)
            # Stalled (typically against a joint limit): a restart is cheaper than waiting.
            score = perr + 0.1 * rerr
            history.append(score)
            stalled = (
                iteration >= _STALL_WINDOW and score > _STALL_RATIO * history[-1 - _STALL_WINDOW]
            )
            if stalled and score > 1e-3:
                break
            step_target = _clamped_target(current, target, perr, rerr)
            self._frame_task.T_world_frame = step_target
            try:
                self._solver.solve(True)
            except RuntimeError:
                # The hard tool task is infeasible here (joint limits): take a soft step.
                self._soft_task.T_world_frame = step_target
                self._soft_solver.solve(True)
            self.robot.update_kinematics()
            q = self._get_arm()
            moved = float(np.max(np.abs(q - previous)))
            previous = q
            settled = moved < _POSTURE_SETTLED
            if perr < POSITION_TOLERANCE and rerr < ROTATION_TOLERANCE and settled:
                break
        current = np.asarray(self.robot.get_T_world_frame(self.tool_frame))
        q = np.clip(self._get_arm(), self.lower, self.upper)
        return q, position_error(current, target), rotation_error(current, target)

    def ik_local(self, target: Matrix, seed: Joints, max_iterations: int = 50) -> Joints:
        """IK from ``seed`` only (no restarts); raise :class:`UnreachableError` if it fails."""
        with self._lock:
            q, perr, rerr = self._converge(target, np.asarray(seed, dtype=float), max_iterations)
        if perr > _ACCEPT_POSITION or rerr > _ACCEPT_ROTATION:
            raise UnreachableError(
                f"IK from the seed did not converge: residual {perr * 1e3:.3f} mm / "
                f"{math.degrees(rerr):.4f} deg, expected ≤ {_ACCEPT_POSITION * 1e3:.3f} mm "
                f"/ {math.degrees(_ACCEPT_ROTATION):.4f} deg",
                best_q=q,
            )
        return self.shift_toward(q, np.asarray(seed, dtype=float))

    def ik_solutions(
        self,
        target: Matrix,
        seed: Sequence[float] | Joints,
        restarts: int = 8,
        max_iterations: int = 60,
        rng: np.random.Generator | None = None,
        extra_seeds: Sequence[Joints] = (),
    ) -> list[IkSolution]:
        """Distinct IK solutions for tool pose ``target`` (world), nearest to ``seed`` first.

        Tries ``seed``, then ``extra_seeds``, then ``restarts`` random seeds. Each solution is
        shifted by 2π toward ``seed`` where the limits allow and ranked by weighted joint
        distance. Raises :class:`UnreachableError` when none converges.
        """
        seed_arr = np.asarray(seed, dtype=float)
        generator = rng if rng is not None else self._rng
        seeds = [seed_arr, *[np.asarray(s, dtype=float) for s in extra_seeds]]
        seeds += [self.random_joints(generator) for _ in range(restarts)]
        found: list[IkSolution] = []
        best_perr = best_rerr = math.inf
        with self._lock:
            for start in seeds:
                q, perr, rerr = self._converge(target, start, max_iterations)
                best_perr, best_rerr = min(best_perr, perr), min(best_rerr, rerr)
                if perr > _ACCEPT_POSITION or rerr > _ACCEPT_ROTATION:
                    continue
                q = self.shift_toward(q, seed_arr)
                if any(np.max(np.abs(s.q - q)) < _DISTINCT for s in found):
                    continue
                found.append(IkSolution(q, self.weighted_distance(q, seed_arr), perr, rerr))
        if not found:
            position = target[:3, 3]
            raise UnreachableError(
                f"no IK solution for the tool at ({position[0]:.4f}, {position[1]:.4f}, "
                f"{position[2]:.4f}) m after {len(seeds)} seeds: best residual "
                f"{best_perr * 1e3:.2f} mm / {math.degrees(best_rerr):.3f} deg, expected ≤ "
                f"{_ACCEPT_POSITION * 1e3:.3f} mm / {math.degrees(_ACCEPT_ROTATION):.4f} deg"
            )
        return sorted(found, key=lambda s: s.distance)

    def ik(
        self,
        target: Matrix,
        seed: Sequence[float] | Joints,
        restarts: int = 8,
        rng: np.random.Generator | None = None,
    ) -> Joints:
        """The IK solution for ``target`` nearest to ``seed`` (weighted joint distance) [rad]."""
        return self.ik_solutions(target, seed, restarts=restarts, rng=rng)[0].q


def _clamped_target(current: Matrix, target: Matrix, perr: float, rerr: float) -> Matrix:
    """``target``, or a pose on the way there at most one step from ``current``."""
    fraction = 1.0
    if perr > _MAX_STEP_POSITION:
        fraction = _MAX_STEP_POSITION / perr
    if rerr > _MAX_STEP_ROTATION:
        fraction = min(fraction, _MAX_STEP_ROTATION / rerr)
    if fraction >= 1.0:
        return target
    return interpolate(current, target, [fraction])[0]


@cache
def arm_kinematics(robot: str) -> ArmKinematics:
    """The process-wide :class:`ArmKinematics` of robot ``robot`` (loaded once)."""
    return ArmKinematics(load_robot(robot))

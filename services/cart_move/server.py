"""The cart_move action server: one generic implementation for every arm (robot data only).

Planning commands are answered while the arm moves (each goal runs on its own worker; planning
itself is serialised on one lock since the planner is single-threaded); only execution is one at
a time: a second EXECUTE_PLANNED_PATH while one runs is rejected ``busy``. Plans are kept by
``plan_id``; EXECUTE with an empty ``plan_id`` runs the latest plan.
"""

from __future__ import annotations

import functools
import itertools
import logging
import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from objectgrabber import transforms as tf
from objectgrabber.bus.action import ActionClient, GoalHandle
from objectgrabber.bus.errors import BusError, GoalInterrupted, ServiceError
from objectgrabber.bus.node import Node
from objectgrabber.bus.service import ServiceClient
from schemas import keys
from schemas.cart_move import PLAN_CHAIN, CartMoveFeedback, CartMoveGoal, CartMoveResult
from schemas.codes import CartCommand, CartReturn, GoalStatus, TrajectoryError
from schemas.frames import FrameRequest
from schemas.geometry import Header, PoseStamped, TransformStamped
from schemas.trajectory import (
    FollowJointTrajectoryFeedback,
    FollowJointTrajectoryGoal,
    FollowJointTrajectoryResult,
    JointState,
    JointTrajectory,
    TrajectoryPoint,
)
from services.cart_move.errors import MotionError, PlanningTimeoutError
from services.cart_move.planner import CollisionQuery, CollisionSource, MotionPlanner, Plan
from services.cart_move.scene import Scene, SceneState

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]

#: Plans kept (oldest dropped first).
MAX_PLANS = 500
#: Extra simulated time allowed beyond a plan's duration before NOT_FINISHED_BEFORE_TIMEOUT [s].
TIMEOUT_MARGIN = 2.0
#: Largest gap allowed between a plan's start and the arm's joints when executing [rad].
START_TOLERANCE = 0.05
#: Largest gap between one chained plan's end and the next one's start [rad].
CHAIN_TOLERANCE = 1e-6
#: The commands that plan a motion (and may chain more with ``then``).
PLAN_COMMANDS = (
    CartCommand.PLAN_PATH_CURRENT_TO_WAITING_POSE,
    CartCommand.PLAN_JSPACE_PATH_CURRENT_TO_CART_GRIPPER_POSE,
    CartCommand.PLAN_PATH_CURRENT_TO_GOAL_GRIPPER_POSE,
    CartCommand.PLAN_PATH_CURRENT_TO_GOAL_DP_XYZ,
    CartCommand.PLAN_JSPACE_PATH_CURRENT_TO_QGOAL,
)
#: Frames that are the world for every robot.
WORLD_FRAMES = ("world",)
#: A simulated clock that goes back by more than this is a restarted executor's (from 0) [s].
CLOCK_RESTART = 1.0
#: Longest wait for the executor to accept a trajectory [s, wall clock]; one that reaches it
#: later is refused by the executor (nothing moves for a request we gave up on).
FOLLOW_ACCEPT = 2.0
#: Longest wait [s, wall clock] after an execution's result for the joint state it names (the
#: executor publishes it before the result; a loaded machine's transport may drop a state
#: sample, and the next comes within 0.1 s even at rest).
END_STATE_WAIT = 0.5


#: The scene's queries in flight: waits for their answers, the state at a tool pose (4×4).
Answers = Callable[[np.ndarray], SceneState]

#: Takes work that may wait until a goal's result is replied (a log line): the action
#: server's :meth:`GoalHandle.after_result`, or :func:`_now`.
Later = Callable[[Callable[[], None]], None]


def _now(fn: Callable[[], None]) -> None:
    """Do ``fn`` now (the :data:`Later` of a caller without an action server)."""
    fn()


#: A planning goal's target pose (4×4 world or None), whether it is a straight line, and the
#: pose of the object it grasps or places (4×4 world or None).
Prepared = tuple[np.ndarray | None, bool, np.ndarray | None]


class CommandFailed(Exception):
    """A command that ends with ``code`` and ``message`` (never executed anything)."""

    def __init__(self, code: CartReturn, message: str) -> None:
        self.code = code
        self.message = message
        super().__init__(message)


class CartMoveServer:
    """Holds the planner, the plans and the live arm state of one fleet."""

    def __init__(self, node: Node, planner: MotionPlanner, scene: Scene) -> None:
        self.node = node
        self.planner = planner
        self.scene = scene
        self.joint_names = list(planner.joint_names)
        self._plans: OrderedDict[str, Plan] = OrderedDict()
        self._latest = ""
        self._ids = itertools.count(1)
        self._plan_lock = threading.Lock()
        self._exec_lock = threading.Lock()
        self._state_lock = threading.Lock()
        self._joints: JointState | None = None
        self._sim_time = 0.0
        self._frames: dict[str, np.ndarray] = {}
        self._frames_inverse: dict[str, np.ndarray] = {}
        #: Planning goals accepted and not yet run, with their scene's queries in flight (by
        #: the goal's id; the goal kept to tell a reused id).
        self._asked: dict[int, tuple[CartMoveGoal, Answers]] = {}
        self._frames_client = ServiceClient[TransformStamped](
            node.session, node.key(keys.FRAMES), TransformStamped, timeout=5.0
        )
        self._follow: ActionClient[Any, FollowJointTrajectoryResult] = ActionClient(
            node.session,
            node.key(keys.FOLLOW_JOINT_TRAJECTORY),
            FollowJointTrajectoryResult,
            FollowJointTrajectoryFeedback,
        )
        # Only the latest message is kept (in Zenoh, no Python callback): it is read when a
        # plan or an execution asks for the joints or the time, so 120 messages a second cost
        # nothing at rest (a callback per message was 2 % of a core).
        self._joint_states = node.latest_subscriber(keys.JOINT_STATES, JointState)

    # ---- live state ----------------------------------------------------------------------
    def _take_latest(self) -> None:
        """Take the newest joint_states message, if one came since the last call (caller holds
        the state lock)."""
        msg = self._joint_states.take()
        if msg is not None and msg is not self._joints:
            self._joints = msg
            self._advance_clock(msg.stamp)

    def _advance_clock(self, t: float) -> None:
        """Keep the latest simulated time (the stamp of joint_states, which the executor
        publishes with every clock message, so the clock itself is not subscribed), but follow
        a restarted executor's clock back to 0 (caller holds the state lock)."""
        if t > self._sim_time or t < self._sim_time - CLOCK_RESTART:
            self._sim_time = t

    def wait_for_joints(self, timeout: float) -> None:
        """Block until the first joint_states message (bounded)."""
        deadline = time.monotonic() + timeout
        while True:
            with self._state_lock:
                self._take_latest()
                if self._joints is not None:
                    return
            if time.monotonic() > deadline:
                raise BusError(f"no joint_states on {self.node.key(keys.JOINT_STATES)}")
            time.sleep(0.02)

    @property
    def sim_time(self) -> float:
        """The latest simulated time [s]."""
        with self._state_lock:
            self._take_latest()
            return self._sim_time

    def current(self) -> tuple[np.ndarray, dict[str, float]]:
        """The arm's joints [rad] and the other joints (fingers) from the latest joint_states."""
        with self._state_lock:
            self._take_latest()
            msg = self._joints
        if msg is None:
            raise CommandFailed(CartReturn.PATH_NOT_VALID, "no joint_states from the executor yet")
        by_name = dict(zip(msg.name, msg.position, strict=True))
        # measured joints may overshoot a limit by a hair while holding at it
        kin = self.planner.kin
        arm = np.clip(np.array([by_name[j] for j in self.joint_names]), kin.lower, kin.upper)
        other = {n: v for n, v in by_name.items() if n not in self.joint_names}
        return arm, other

    # ---- frames ----------------------------------------------------------------------------
    def world_from(self, frame: str) -> np.ndarray:
        """T_world_frame (4×4) for a frame connected to ``world`` (cached: static frames)."""
        if frame in WORLD_FRAMES:
            return np.eye(4)
        if frame not in self._frames:
            try:
                reply = self._frames_client.call(FrameRequest("world", frame))
            except ServiceError as exc:
                raise CommandFailed(
                    CartReturn.PATH_NOT_VALID, f"frame {frame!r}: {exc.message}"
                ) from exc
            except BusError as exc:
                raise CommandFailed(CartReturn.PATH_NOT_VALID, f"frames service: {exc}") from exc
            t = reply.transform
            self._frames[frame] = tf.make(t.translation.as_list(), t.rotation.as_list())
        return self._frames[frame]

    def frame_from_world(self, frame: str) -> np.ndarray:
        """T_frame_world (4×4), the inverse of :meth:`world_from` (cached likewise)."""
        inverse = self._frames_inverse.get(frame)
        if inverse is None:
            inverse = self._frames_inverse[frame] = tf.inverse(self.world_from(frame))
        return inverse

    def goal_in_world(self, goal: CartMoveGoal) -> np.ndarray:
        """The requested gripper pose in world (4×4)."""
        if goal.des_pose_gripper is None:
            raise CommandFailed(CartReturn.PATH_NOT_VALID, "des_pose_gripper is required")
        stamped = goal.des_pose_gripper
        return self.world_from(stamped.header.frame_id) @ tf.from_pose(stamped.pose)

    # ---- commands --------------------------------------------------------------------------
    def accept(self, goal: CartMoveGoal) -> str | None:
        """Reject a second execution while one runs."""
        # claimed here, under the action server's lock, so two goals cannot both get in
        executing = goal.command_code == CartCommand.EXECUTE_PLANNED_PATH
        if executing and not self._exec_lock.acquire(blocking=False):
            return "busy"
        if goal.command_code in PLAN_COMMANDS:
            # the scene's queries go out now, before the goal's worker starts (on this thread,
            # not beside the send_goal reply: 0.2-0.3 ms of the worker's wait for the GIL)
            self._asked[id(goal)] = (goal, self.scene.ask())
        return None

    def run(self, handle: GoalHandle[CartMoveGoal]) -> CartMoveResult:
        """Run one command; failures are results with cart_move's codes."""
        goal = handle.goal
        asked = self._asked.pop(id(goal), None)
        answers = asked[1] if asked is not None and asked[0] is goal else None
        try:
            code = CartCommand(goal.command_code)
        except ValueError:
            known = ", ".join(f"{c.value} {c.name}" for c in CartCommand)
            return CartMoveResult(
                CartReturn.COMMAND_CODE_NOT_RECOGNIZED,
                f"unknown command_code {goal.command_code}; known: {known}",
            )
        try:
            if code == CartCommand.EXECUTE_PLANNED_PATH:
                try:
                    _only_plans_chain(code, goal)
                    return self.execute(handle)
                finally:
                    self._exec_lock.release()  # claimed by accept()
            _only_plans_chain(code, goal)
            return self.query_or_plan(code, goal, handle.after_result, answers)
        except (CommandFailed, PlanningTimeoutError, MotionError) as exc:
            failure, message = _failure(exc)
            return CartMoveResult(int(failure), message, goal.plan_id)

    def _q_start(self, goal: CartMoveGoal, q_now: np.ndarray | None = None) -> np.ndarray:
        """The goal's ``q_start``, else the arm's joints (``q_now`` when the caller has them)."""
        if goal.q_start:
            if len(goal.q_start) != len(self.joint_names):
                raise CommandFailed(
                    CartReturn.PATH_NOT_VALID,
                    f"q_start has {len(goal.q_start)} values, expected "
                    f"{len(self.joint_names)} ({', '.join(self.joint_names)})",
                )
            return np.array(goal.q_start, dtype=float)
        return self.current()[0] if q_now is None else q_now

    def _tool_stamped(self, q: np.ndarray, frame: str, stamp: float | None = None) -> PoseStamped:
        """The tool pose at joints ``q`` [rad] in ``frame``, stamped ``stamp`` [s] (default:
        the latest simulated time)."""
        t = self.frame_from_world(frame) @ self.planner.tool_pose(q)
        return PoseStamped(tf.to_pose(t), Header(frame, self.sim_time if stamp is None else stamp))

    def query_or_plan(
        self,
        code: CartCommand,
        goal: CartMoveGoal,
        later: Later = _now,
        answers: Answers | None = None,
    ) -> CartMoveResult:
        """Every command but execution; its log line handed to ``later`` (the action server
        calls it once the result is replied: a line costs ~0.2 ms in a fleet's service); a
        plan's scene from ``answers`` when its queries were sent as the goal was accepted."""
        if code == CartCommand.ARM_TEST_MODE:
            q, _ = self.current()
            return CartMoveResult(
                CartReturn.SUCCESS, f"cart_move ready ({len(q)} joints)", q_arm=q.tolist()
            )
        if code in (CartCommand.GET_TOOL_POSE, CartCommand.GET_Q_DATA):
            q, _ = self.current()
            frame = (
                goal.des_pose_gripper.header.frame_id
                if goal.des_pose_gripper
                else ("system_ref_frame")
            )
            return CartMoveResult(
                0, "", q_arm=q.tolist(), current_pose_gripper=self._tool_stamped(q, frame)
            )
        if code == CartCommand.TIME_RESCALE_PLANNED_TRAJECTORY:
            plan_id, plan = self._plan_by_id(goal.plan_id)
            with self._plan_lock:
                plan = self.planner.rescale(plan, goal.time_scale_stretch_factor)
            self._plans[plan_id] = plan
            return self._plan_result(plan_id, plan, "rescaled")
        if goal.then:
            return self.plan_chain(code, goal, later, answers)
        plan_id, plan, took = self._plan_all(
            [(code, goal)], [self._prepare(code, goal)], answers=answers
        )[0]
        message = _planned(plan, took)
        later(functools.partial(log.info, "%s %s (%.3f s)", plan_id, message, plan.duration))
        return self._plan_result(plan_id, plan, message)

    def plan_chain(
        self,
        code: CartCommand,
        goal: CartMoveGoal,
        later: Later = _now,
        answers: Answers | None = None,
    ) -> CartMoveResult:
        """A goal with ``then``: its motions planned one from the other's end against one scene;
        a failing motion ends the chain with its code, the motions before it in ``plans``."""
        steps: list[tuple[CartCommand, CartMoveGoal]] = [(code, goal)]
        for k, step in enumerate(goal.then, start=1):
            try:
                step_code = CartCommand(step.command_code)
            except ValueError:
                step_code = None
            if step_code not in PLAN_COMMANDS:
                raise CommandFailed(
                    CartReturn.COMMAND_CODE_NOT_RECOGNIZED,
                    f"then[{k - 1}]: command_code {step.command_code} is not a planning command "
                    f"({', '.join(f'{c.value} {c.name}' for c in PLAN_COMMANDS)})",
                )
            if step.q_start or step.then:
                raise CommandFailed(
                    CartReturn.PATH_NOT_VALID,
                    f"then[{k - 1}]: a chained motion starts where the one before it ends: "
                    "leave its q_start and then empty",
                )
            steps.append((step_code, step))
        prepared: list[Prepared] = []
        done: list[tuple[str, Plan, float]] = []
        try:
            for step_code, step in steps:
                prepared.append(self._prepare(step_code, step))
        except CommandFailed as exc:
            failed = steps[len(prepared)][0]
            raise CommandFailed(
                exc.code, f"motion {len(prepared) + 1} of {len(steps)} ({failed.name}): {exc}"
            ) from exc
        try:
            self._plan_all(steps, prepared, done, answers)
        except (CommandFailed, PlanningTimeoutError, MotionError) as exc:
            failed, failed_goal = steps[len(done)]
            code_, message = _failure(exc)
            return CartMoveResult(
                int(code_),
                f"motion {len(done) + 1} of {len(steps)} ({failed.name}): {message}",
                failed_goal.plan_id,
                plans=[self._plan_result(i, p, _planned(p, t)) for i, p, t in done],
            )
        now = self.sim_time  # one stamp for the request's results
        results = [self._plan_result(i, p, _planned(p, t), now) for i, p, t in done]
        # one line a request, written once the result is on its way
        later(
            lambda: log.info(
                "%s", "; ".join(f"{i} {_planned(p, t)} ({p.duration:.3f} s)" for i, p, t in done)
            )
        )
        last = results[-1]
        return CartMoveResult(
            0,
            f"{len(done)} motions planned in {sum(t for _, _, t in done) * 1e3:.0f} ms: "
            f"{sum(p.duration for _, p, _ in done):.3f} s",
            PLAN_CHAIN.join(r.plan_id for r in results),
            sum(r.computed_arrival_time for r in results),
            last.q_arm,
            last.current_pose_gripper,
            results,
        )

    def _plan_all(
        self,
        steps: Sequence[tuple[CartCommand, CartMoveGoal]],
        prepared: Sequence[Prepared],
        done: list[tuple[str, Plan, float]] | None = None,
        answers: Answers | None = None,
    ) -> list[tuple[str, Plan, float]]:
        """Plan ``steps`` (planning commands, :meth:`_prepare`-d) in order, the first from its
        ``q_start`` (or the arm's joints), each next one from the previous plan's end, against
        one scene asked from the simulator as the request starts (every request asks again: a
        model spawned since the last one counts); each plan stored as it is made and appended to
        ``done`` (with its planning time [s]); ``answers``: the scene's queries already sent
        (as the goal was accepted)."""
        done = [] if done is None else done
        # the scene's queries first: answered while the joints, the tool and the path are made
        if answers is None:
            answers = self.scene.ask()
        q_now, other = self.current()
        q0 = self._q_start(steps[0][1], q_now)
        with self._plan_lock:
            checker = self.planner.checker
            tool_now = self.planner.tool_pose(q_now)

            @functools.cache
            def world() -> SceneState:
                state = answers(tool_now)
                if checker is not None:
                    checker.set_world(self.scene.obstacles(state))
                    if other:
                        checker.set_other_joints(
                            {k: v for k, v in other.items() if k in checker.known_joints}
                        )
                return state

            for (code, goal), (target, line, object_pose) in zip(steps, prepared, strict=True):
                collision = functools.cache(
                    functools.partial(self._query, world, tool_now, line, object_pose)
                )
                started = time.perf_counter()
                plan = self._make_plan(code, goal, q0, target, goal.speed_factor, collision)
                took = time.perf_counter() - started
                plan_id = goal.plan_id or f"plan-{next(self._ids)}"
                self._store(plan_id, plan)
                done.append((plan_id, plan, took))
                q0 = plan.q_end
        return done

    def _query(
        self,
        world: Callable[[], SceneState],
        tool: np.ndarray,
        line: bool,
        object_pose: np.ndarray | None,
    ) -> CollisionQuery:
        """One plan's collision query against the scene ``world()`` (tool pose 4×4 now)."""
        return self.scene.query(world(), tool, line, object_pose)

    def _prepare(self, code: CartCommand, goal: CartMoveGoal) -> Prepared:
        """A planning goal's target pose (4×4 world, None unless it names one), whether it is a
        straight line, and its object pose (4×4 world or None); bad input raises
        :class:`CommandFailed`."""
        if code == CartCommand.PLAN_JSPACE_PATH_CURRENT_TO_QGOAL and len(goal.q_goal) != len(
            self.joint_names
        ):
            raise CommandFailed(
                CartReturn.PATH_NOT_VALID,
                f"q_goal has {len(goal.q_goal)} values, expected "
                f"{len(self.joint_names)} ({', '.join(self.joint_names)})",
            )
        target = (
            self.goal_in_world(goal)
            if code
            in (
                CartCommand.PLAN_JSPACE_PATH_CURRENT_TO_CART_GRIPPER_POSE,
                CartCommand.PLAN_PATH_CURRENT_TO_GOAL_GRIPPER_POSE,
            )
            else None
        )
        line = code in (
            CartCommand.PLAN_PATH_CURRENT_TO_GOAL_GRIPPER_POSE,
            CartCommand.PLAN_PATH_CURRENT_TO_GOAL_DP_XYZ,
        )
        object_pose = (
            None
            if goal.object_pose is None
            else self.world_from(goal.object_pose.header.frame_id)
            @ tf.from_pose(goal.object_pose.pose)
        )
        return target, line, object_pose

    def _make_plan(
        self,
        code: CartCommand,
        goal: CartMoveGoal,
        q0: np.ndarray,
        target: np.ndarray | None,
        f: float,
        query: CollisionSource,
    ) -> Plan:
        p = self.planner
        budget = goal.planning_budget
        if code == CartCommand.PLAN_PATH_CURRENT_TO_WAITING_POSE:
            return p.plan_waiting(q0, f, query, budget)
        if code == CartCommand.PLAN_JSPACE_PATH_CURRENT_TO_CART_GRIPPER_POSE:
            assert target is not None
            return p.plan_joint_to_pose(q0, target, f, query, budget)
        if code == CartCommand.PLAN_PATH_CURRENT_TO_GOAL_GRIPPER_POSE:
            assert target is not None
            return p.plan_line(q0, target, f, query)
        if code == CartCommand.PLAN_PATH_CURRENT_TO_GOAL_DP_XYZ:
            return p.plan_line_dp(q0, goal.arm_dp, f, query)
        if code == CartCommand.PLAN_JSPACE_PATH_CURRENT_TO_QGOAL:
            return p.plan_joint(q0, goal.q_goal, f, query, budget=budget)
        raise CommandFailed(CartReturn.COMMAND_CODE_NOT_RECOGNIZED, f"{code.name} is not a plan")

    def _store(self, plan_id: str, plan: Plan) -> None:
        self._plans[plan_id] = plan
        self._plans.move_to_end(plan_id)
        self._latest = plan_id
        while len(self._plans) > MAX_PLANS:
            self._plans.popitem(last=False)

    def _plan_by_id(self, plan_id: str) -> tuple[str, Plan]:
        key = plan_id or self._latest
        if key not in self._plans:
            raise CommandFailed(
                CartReturn.PATH_NOT_VALID,
                f"no plan {plan_id!r}" if plan_id else "no plan yet: plan first",
            )
        return key, self._plans[key]

    def _plan_result(
        self, plan_id: str, plan: Plan, message: str, stamp: float | None = None
    ) -> CartMoveResult:
        """One plan's result; its end's tool pose stamped ``stamp`` [s] (default: now)."""
        return CartMoveResult(
            0,
            f"{message}: {plan.duration:.3f} s (time-optimal bound {plan.bound:.3f} s)",
            plan_id,
            plan.duration,
            [float(v) for v in plan.q_end],
            self._tool_stamped(plan.q_end, "system_ref_frame", stamp),
        )

    # ---- execution ---------------------------------------------------------------------------
    def execute(self, handle: GoalHandle[CartMoveGoal]) -> CartMoveResult:
        """Send a plan to the executor and wait, bounded in simulated time (the caller holds
        the execution claim taken by :meth:`accept`)."""
        plan_id, plans = self._chain_by_id(handle.goal.plan_id)
        q_now, _ = self.current()
        gap = float(np.max(np.abs(q_now - plans[0].q_start)))
        if gap > START_TOLERANCE:
            raise CommandFailed(
                CartReturn.PATH_NOT_VALID,
                f"plan {plan_id} starts {gap:.3f} rad away from the arm's "
                f"joints (at most {START_TOLERANCE} rad): plan again",
            )
        return self._follow_plan(handle, plan_id, plans)

    def _chain_by_id(self, plan_id: str) -> tuple[str, list[Plan]]:
        """The plan ``plan_id``, or the chain ``"a+b+…"`` of plans each starting where the one
        before it ends (a plan whose own id contains ``+`` is found under its own id)."""
        if plan_id in self._plans or PLAN_CHAIN not in plan_id:
            key, plan = self._plan_by_id(plan_id)
            return key, [plan]
        parts = plan_id.split(PLAN_CHAIN)
        if not all(parts):
            raise CommandFailed(
                CartReturn.PATH_NOT_VALID,
                f"chain {plan_id!r} has an empty plan id; expected ids joined by {PLAN_CHAIN!r}",
            )
        chain = [self._plan_by_id(part) for part in parts]
        for (a_id, a), (b_id, b) in itertools.pairwise(chain):
            gap = float(np.max(np.abs(a.q_end - b.q_start)))
            if gap > CHAIN_TOLERANCE:
                raise CommandFailed(
                    CartReturn.PATH_NOT_VALID,
                    f"plan {b_id} starts {gap:.4f} rad away from the end of {a_id}: chain plans "
                    "planned one from the other's end (q_start = the previous plan's q_arm)",
                )
        return plan_id, [plan for _, plan in chain]

    def _follow_plan(
        self, handle: GoalHandle[CartMoveGoal], plan_id: str, plans: list[Plan]
    ) -> CartMoveResult:
        trajectory = to_joint_trajectory(plans)
        duration = sum(plan.duration for plan in plans)

        def on_feedback(fb: FollowJointTrajectoryFeedback) -> None:
            handle.publish_feedback(CartMoveFeedback(fb.progress, fb.time, "executing"))

        try:
            goal = self._follow.send_goal(
                FollowJointTrajectoryGoal(trajectory), on_feedback, timeout=FOLLOW_ACCEPT
            )
        except BusError as exc:
            raise CommandFailed(CartReturn.PATH_NOT_VALID, f"executor: {exc}") from exc
        started = self.sim_time
        bound = duration + TIMEOUT_MARGIN
        stop = threading.Event()
        watchdog = threading.Thread(
            target=self._watch, args=(handle, started, bound, stop), daemon=True
        )
        watchdog.start()
        timed_out = False
        try:
            while True:
                try:
                    outcome = goal.result(timeout=3600.0, interrupt=stop)
                    break
                except GoalInterrupted:
                    timed_out = not handle.cancel_requested
                    goal.cancel()
                    stop = threading.Event()
        except BusError as exc:
            raise CommandFailed(CartReturn.PATH_NOT_VALID, f"executor: {exc}") from exc
        finally:
            stop.set()
        self._wait_for_state(outcome.result.stamp)
        q_end, _ = self.current()
        pose = self._tool_stamped(q_end, "system_ref_frame")
        if timed_out:
            return CartMoveResult(
                CartReturn.NOT_FINISHED_BEFORE_TIMEOUT,
                f"not finished within {bound:.2f} s of simulated time; stopped",
                plan_id,
                duration,
                q_end.tolist(),
                pose,
            )
        if outcome.status == GoalStatus.CANCELED or handle.cancel_requested:
            return CartMoveResult(
                CartReturn.NOT_FINISHED_BEFORE_TIMEOUT,
                f"cancelled: {outcome.result.message}",
                plan_id,
                duration,
                q_end.tolist(),
                pose,
            )
        if outcome.result.error_code != TrajectoryError.SUCCESSFUL:
            return CartMoveResult(
                CartReturn.NOT_FINISHED_BEFORE_TIMEOUT,
                f"executor: {outcome.result.message}",
                plan_id,
                duration,
                q_end.tolist(),
                pose,
            )
        return CartMoveResult(
            0,
            f"executed {plan_id} ({duration:.3f} s)",
            plan_id,
            duration,
            q_end.tolist(),
            pose,
        )

    def _wait_for_state(self, stamp: float) -> None:
        """Wait (at most :data:`END_STATE_WAIT`) for a joint state stamped ``stamp`` [s,
        simulated] or later: the arm where an execution left it, so that the result's joints
        and pose, and the next request's, are the end's, not a state from before it."""
        deadline = time.monotonic() + END_STATE_WAIT
        while self.sim_time < stamp:
            if time.monotonic() > deadline:
                log.warning(
                    "no joint state at %.3f s within %.1f s of the execution's result (latest "
                    "%.3f s): the result's joints may be older than the end",
                    stamp,
                    END_STATE_WAIT,
                    self.sim_time,
                )
                return
            time.sleep(0.002)

    def _watch(
        self, handle: GoalHandle[CartMoveGoal], started: float, bound: float, stop: threading.Event
    ) -> None:
        """Interrupt the wait on cancel or when simulated time passes the bound."""
        while not stop.wait(0.002):
            if handle.cancel_requested or self.sim_time - started > bound:
                stop.set()
                return


def _only_plans_chain(code: CartCommand, goal: CartMoveGoal) -> None:
    """Refuse ``then`` on a command that does not plan."""
    if goal.then and code not in PLAN_COMMANDS:
        raise CommandFailed(
            CartReturn.PATH_NOT_VALID, f"then chains planning commands, not {code.name}"
        )


def _failure(exc: CommandFailed | MotionError) -> tuple[CartReturn, str]:
    """A failed command's return code and message."""
    if isinstance(exc, CommandFailed):
        return exc.code, exc.message
    if isinstance(exc, PlanningTimeoutError):
        return CartReturn.NOT_FINISHED_BEFORE_TIMEOUT, str(exc)
    return CartReturn.PATH_NOT_VALID, str(exc)


def _planned(plan: Plan, took: float) -> str:
    """The message of one plan made in ``took`` [s]."""
    return f"{plan.kind} planned by {plan.planner} in {took * 1e3:.0f} ms"


def to_joint_trajectory(chain: Sequence[Plan], max_points: int = 2000) -> JointTrajectory:
    """Plans run one after the other (often just one) as timed points (positions,
    velocities, accelerations) for the executor."""
    parts: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray]] = []
    offset = 0.0
    for k, plan in enumerate(chain):
        first = 0 if k == 0 else 1  # a chained plan's first point is the previous one's last
        parts.append(
            (
                plan.times[first:] + offset,
                plan.positions[first:],
                plan.velocities[first:],
                plan.accelerations[first:],
            )
        )
        offset += plan.duration
    t, q, qd, qdd = (np.concatenate([part[i] for part in parts]) for i in range(4))
    n = len(t)
    step = max(1, math.ceil(n / max_points))
    index = list(range(0, n, step))
    if index[-1] != n - 1:
        index.append(n - 1)
    points = [
        TrajectoryPoint(
            [float(v) for v in q[i]],
            float(t[i]),
            [float(v) for v in qd[i]],
            [float(v) for v in qdd[i]],
        )
        for i in index
    ]
    return JointTrajectory(list(chain[0].joint_names), points)

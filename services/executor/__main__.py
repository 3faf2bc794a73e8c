"""The executor: ``python -m services.executor --fleet F [--rate realtime|max|FACTOR] [--gui]``.

A PyBullet world (the fleet's robot at its waiting pose, the table, the toy block) that executes
timed joint trajectories (action ``follow_joint_trajectory``), publishes ``joint_states``,
``clock`` and ``hw/state``, drives the gripper hardware (``hw/vacuum``, ``hw/fingers``),
answers the simulator services ``sim/*`` (poses in ``world``) and, when the world file has a
camera, ``camera/info`` and ``camera/depth`` (docs/perception.md).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from collections.abc import Callable
from typing import Any

import msgspec

from compose.fleet import FleetSpec
from objectgrabber.bus.action import GoalHandle
from objectgrabber.bus.errors import ServiceError
from objectgrabber.bus.node import Node
from schemas import keys
from schemas.camera import CameraInfoRequest, DepthRequest
from schemas.codes import ErrorCode, TrajectoryError
from schemas.sim import (
    Empty,
    FingersCommand,
    HardwareState,
    ListModels,
    ModelList,
    ModelName,
    ModelState,
    Ok,
    Snapshot,
    SnapshotReply,
    SpawnModel,
    VacuumCommand,
)
from schemas.trajectory import (
    Clock,
    FollowJointTrajectoryGoal,
    FollowJointTrajectoryResult,
    JointState,
)
from services.executor.errors import (
    ArmBusyError,
    ExecutorError,
    InvalidTrajectoryError,
    ModelOverlapError,
    UnknownModelError,
)
from services.executor.sim_loop import SimLoop, parse_rate
from services.executor.world import SimWorld
from services.runtime import run_node

log = logging.getLogger("executor")

#: Wall-clock period of follow_joint_trajectory feedback [s].
FEEDBACK_PERIOD = 0.05
#: Longest time between two hw/state publications while it does not change [s, wall clock].
HW_STATE_HEARTBEAT = 1.0
#: How often a running trajectory checks for a cancel request [s, wall clock].
CANCEL_POLL = 0.002


def guarded(func: Callable[[Any], Any]) -> Callable[[Any], Any]:
    """Map the executor's exceptions onto structured error replies."""

    def wrapper(request: Any) -> Any:
        try:
            return func(request)
        except UnknownModelError as exc:
            raise ServiceError(ErrorCode.UNKNOWN_MODEL, str(exc)) from exc
        except ModelOverlapError as exc:
            raise ServiceError(ErrorCode.MODEL_OVERLAP, str(exc)) from exc
        except (ExecutorError, ValueError) as exc:
            raise ServiceError(ErrorCode.INVALID_REQUEST, str(exc)) from exc

    return wrapper


def acknowledged(func: Callable[[Any], None]) -> Callable[[Any], Ok]:
    """A handler that returns nothing, answered with ``{"ok": true}``."""

    def wrapper(request: Any) -> Ok:
        func(request)
        return Ok()

    return wrapper


def follow(
    world: SimWorld,
    handle: GoalHandle[FollowJointTrajectoryGoal],
    publish_state: Callable[[], float],
) -> Any:
    """Execute one trajectory: validate, start, report feedback, honour cancel; at its end
    publish the state before the result is replied (``publish_state``), so that a client
    that reads the arm after the result finds the state at the end, never one from before:
    the periodic publication may come a step later, or, at most 250 a second, many steps
    later while a loaded machine's simulation catches up."""
    try:
        execution = world.follow_trajectory(handle.goal.trajectory)
    except InvalidTrajectoryError as exc:
        return FollowJointTrajectoryResult(exc.error_code, str(exc))
    except ArmBusyError as exc:
        return FollowJointTrajectoryResult(TrajectoryError.INVALID_GOAL, str(exc))
    cancelled = False
    last_feedback = 0.0
    while not execution.wait(CANCEL_POLL):
        if handle.cancel_requested and not cancelled:
            world.cancel_trajectory()
            cancelled = True
        now = time.monotonic()
        if now - last_feedback >= FEEDBACK_PERIOD:
            handle.publish_feedback(execution.feedback())
            last_feedback = now
    handle.publish_feedback(execution.feedback())
    result = execution.result
    assert result is not None
    return msgspec.structs.replace(result, stamp=publish_state())


def setup(node: Node, fleet: FleetSpec, args: argparse.Namespace) -> None:
    """Load the world, serve everything, start the simulation thread."""
    world = SimWorld(fleet.robot, fleet.world, gui=args.gui, fleet=node.fleet)
    node.add_closable(world)
    joint_states = node.publisher(keys.JOINT_STATES, JointState)
    clock = node.publisher(keys.CLOCK, Clock)
    hw_state = node.publisher(keys.hw(keys.HW_STATE), HardwareState)

    def publish_state() -> float:
        """joint_states and clock now; the state's stamp [s, simulated]."""
        with world.lock:  # a state published after a reset is never the older one
            state = world.joint_state()
            joint_states.put(state)
            clock.put(Clock(state.stamp))
            return state.stamp

    def reset() -> None:
        """Reset the world and publish its new state before the reply, so that a client's next
        request (a plan from the current joints, say) finds subscribers already up to date."""
        with world.lock:
            world.reset()
            publish_state()

    last_hw: HardwareState | None = None  # the last hw/state published ...
    last_hw_at = -math.inf  # ... and when [s, wall clock]

    def publish_hw_state() -> None:
        """hw/state when it changed, and once a second while it does not (a heartbeat for a
        watcher that just subscribed; the latest is always a query away)."""
        nonlocal last_hw, last_hw_at
        state = world.hardware_state()
        now = time.monotonic()
        if state != last_hw or now - last_hw_at >= HW_STATE_HEARTBEAT:
            hw_state.put(state)
            last_hw, last_hw_at = state, now

    loop = SimLoop(world, parse_rate(args.rate), publish_state, publish_hw_state)
    # The world's cheap services run on the simulation thread between two steps while it runs
    # flat out (services/executor/between_steps.py), on Zenoh's thread otherwise; the snapshot
    # and the camera keep their worker (a render takes 10-50 ms). get_model_state is polled: its
    # queries wait in a channel that the stepping thread empties after every step.

    node.action_server(
        keys.FOLLOW_JOINT_TRAJECTORY,
        FollowJointTrajectoryGoal,
        lambda handle: follow(world, handle, publish_state),
        lambda message: FollowJointTrajectoryResult(TrajectoryError.INVALID_GOAL, message),
    )
    model_states = node.service(
        keys.sim(keys.GET_MODEL_STATE),
        ModelName,
        guarded(lambda r: ModelState(r.model_name, world.get_model_state(r.model_name))),
        dispatch=loop.dispatch,
        polled=True,  # the frequent query: answered by the stepping thread itself
    )
    loop.between_steps.poll(model_states)
    node.service(
        keys.sim(keys.SET_MODEL_STATE),
        ModelState,
        guarded(acknowledged(lambda r: world.set_model_state(r.model_name, r.pose))),
        dispatch=loop.dispatch,
    )
    node.service(
        keys.sim(keys.LIST_MODELS),
        ListModels,
        guarded(lambda r: ModelList(world.list_models(), world.model_parts() if r.details else [])),
        dispatch=loop.dispatch,
    )
    node.service(
        keys.sim(keys.SPAWN_MODEL),
        SpawnModel,
        guarded(
            acknowledged(
                lambda r: world.spawn_model(
                    r.model_name, r.shape, r.size, r.mass, r.pose, tuple(r.color)
                )
            )
        ),
        dispatch=loop.dispatch,
    )
    node.service(
        keys.sim(keys.DELETE_MODEL),
        ModelName,
        guarded(acknowledged(lambda r: world.delete_model(r.model_name))),
        dispatch=loop.dispatch,
    )
    node.service(
        keys.sim(keys.RESET),
        Empty,
        guarded(acknowledged(lambda r: reset())),
        dispatch=loop.dispatch,
    )
    node.service(
        keys.sim(keys.SNAPSHOT),
        Snapshot,
        guarded(lambda r: SnapshotReply(world.snapshot(r.width, r.height, r.eye, r.target))),
        workers=1,
    )
    if world.camera is not None:
        node.service(keys.CAMERA_INFO, CameraInfoRequest, guarded(lambda r: world.camera_info()))
        node.service(
            keys.CAMERA_DEPTH,
            DepthRequest,
            guarded(lambda r: world.depth_image(r.with_rgb)),
            workers=1,
        )
    node.service(
        keys.hw(keys.VACUUM),
        VacuumCommand,
        guarded(lambda r: world.set_vacuum(r.enable)),
        dispatch=loop.dispatch,
    )
    node.service(
        keys.hw(keys.FINGERS),
        FingersCommand,
        guarded(lambda r: world.set_fingers(r.position, r.max_effort)),
        dispatch=loop.dispatch,
    )
    node.service(
        keys.hw(keys.HW_STATE),
        Empty,
        guarded(lambda r: world.hardware_state()),
        dispatch=loop.dispatch,
    )
    loop.start()
    node.add_closable(loop)
    log.info("%s world loaded; rate %s", fleet.robot, args.rate)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Executor options."""
    parser.add_argument(
        "--rate",
        default="realtime",
        help="simulated-time speed: realtime (default), max, or a factor",
    )
    parser.add_argument(
        "--gui", action="store_true", help="open PyBullet's window (needs a display)"
    )


def main() -> int:
    """Entry point."""
    return run_node(
        keys.EXECUTOR,
        setup,
        description=__doc__ or "",
        add_arguments=add_arguments,
        shared_memory=True,  # it sends the depth images
    )


if __name__ == "__main__":
    sys.exit(main())

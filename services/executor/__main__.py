"""The executor: ``python -m services.executor --fleet F [--rate realtime|max|FACTOR] [--gui]``.

A PyBullet world (the fleet's robot at its waiting pose, the table, the toy block) that executes
timed joint trajectories (action ``follow_joint_trajectory``), publishes ``joint_states``,
``clock`` and ``hw/state``, drives the gripper hardware (``hw/vacuum``, ``hw/fingers``) and
answers the simulator services ``sim/*`` (poses in ``world``).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Callable
from typing import Any

from compose.fleet import FleetSpec
from objectgrabber.bus.action import GoalHandle
from objectgrabber.bus.errors import ServiceError
from objectgrabber.bus.node import Node, run_node
from schemas.codes import ErrorCode, TrajectoryError
from schemas.sim import (
    Empty,
    FingersCommand,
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

log = logging.getLogger("executor")

#: Wall-clock period of follow_joint_trajectory feedback [s].
FEEDBACK_PERIOD = 0.05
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


def follow(world: SimWorld, handle: GoalHandle[FollowJointTrajectoryGoal]) -> Any:
    """Execute one trajectory: validate, start, report feedback, honour cancel."""
    try:
        execution = world.follow_trajectory(handle.goal.trajectory)
    except InvalidTrajectoryError as exc:
        return FollowJointTrajectoryResult(exc.error_code, str(exc))
    except ArmBusyError as exc:
        return FollowJointTrajectoryResult(int(TrajectoryError.INVALID_GOAL), str(exc))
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
    return result


def setup(node: Node, fleet: FleetSpec, args: argparse.Namespace) -> None:
    """Load the world, serve everything, start the simulation thread."""
    world = SimWorld(fleet.robot, fleet.world, gui=args.gui)
    node.add_closable(world)
    joint_states = node.publisher("joint_states")
    clock = node.publisher("clock")
    hw_state = node.publisher("hw/state")

    def publish_state() -> None:
        with world.lock:  # a state published after a reset is never the older one
            joint_states.put(world.joint_state())
            clock.put(Clock(world.sim_time))

    def reset() -> None:
        """Reset the world and publish its new state before the reply, so that a client's next
        request (a plan from the current joints, say) finds subscribers already up to date."""
        with world.lock:
            world.reset()
            publish_state()

    loop = SimLoop(
        world, parse_rate(args.rate), publish_state, lambda: hw_state.put(world.hardware_state())
    )

    node.action_server(
        "follow_joint_trajectory",
        FollowJointTrajectoryGoal,
        lambda handle: follow(world, handle),
        lambda message: FollowJointTrajectoryResult(int(TrajectoryError.INVALID_GOAL), message),
    )
    node.service(
        "sim/get_model_state",
        ModelName,
        guarded(lambda r: ModelState(r.model_name, world.get_model_state(r.model_name))),
    )
    node.service(
        "sim/set_model_state",
        ModelState,
        guarded(acknowledged(lambda r: world.set_model_state(r.model_name, r.pose))),
    )
    node.service(
        "sim/list_models",
        ListModels,
        guarded(lambda r: ModelList(world.list_models(), world.model_parts() if r.details else [])),
    )
    node.service(
        "sim/spawn_model",
        SpawnModel,
        guarded(
            acknowledged(
                lambda r: world.spawn_model(
                    r.model_name, r.shape, r.size, r.mass, r.pose, tuple(r.color)
                )
            )
        ),
    )
    node.service(
        "sim/delete_model",
        ModelName,
        guarded(acknowledged(lambda r: world.delete_model(r.model_name))),
    )
    node.service("sim/reset", Empty, guarded(acknowledged(lambda r: reset())))
    node.service(
        "sim/snapshot",
        Snapshot,
        guarded(lambda r: SnapshotReply(world.snapshot(r.width, r.height, r.eye, r.target))),
        workers=1,
    )
    node.service("hw/vacuum", VacuumCommand, guarded(lambda r: world.set_vacuum(r.enable)))
    node.service(
        "hw/fingers", FingersCommand, guarded(lambda r: world.set_fingers(r.position, r.max_effort))
    )
    node.service("hw/state", Empty, guarded(lambda r: world.hardware_state()))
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
    return run_node("executor", setup, description=__doc__ or "", add_arguments=add_arguments)


if __name__ == "__main__":
    sys.exit(main())

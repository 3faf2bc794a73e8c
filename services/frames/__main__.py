"""The frames service: ``python -m services.frames --fleet F``.

Serves the frame tree of the fleet's robot: its static frames (``robots/<robot>/robot.toml``)
and every link of its URDF, moved by the latest ``joint_states`` (as robot_state_publisher
feeds tf2): ``{"target_frame", "source_frame"}`` → the pose of ``source_frame`` in
``target_frame``, stamped with the joint states' time [s] when a moving frame is involved. When
the fleet's world file has a camera, its ``camera_optical_frame`` is a static frame too.
"""

from __future__ import annotations

import argparse
import sys

from compose.fleet import FleetSpec
from objectgrabber import transforms as tf
from objectgrabber.bus.errors import ServiceError
from objectgrabber.bus.node import Node
from objectgrabber.frame_tree import FrameTree, NotConnectedError, UnknownFrameError
from robots.kinematics import LinkPoses, NoJointStatesError, kinematic_urdf
from robots.spec import StaticFrame, load_robot
from robots.world_file import load_world
from schemas import keys
from schemas.camera import OPTICAL_FRAME
from schemas.codes import ErrorCode
from schemas.frames import FrameRequest
from schemas.geometry import Header, TransformStamped
from schemas.trajectory import JointState
from services.runtime import run_node


def camera_frames(world: str) -> list[StaticFrame]:
    """The world's camera optical frame in ``world`` (none when the world has no camera)."""
    camera = load_world(world).camera
    if camera is None:
        return []
    pose = tf.to_pose(tf.look_at(camera.eye, camera.target))
    q = pose.orientation
    return [StaticFrame(OPTICAL_FRAME, "world", pose.position.as_list(), (q.x, q.y, q.z, q.w))]


def handle(
    tree: FrameTree, request: FrameRequest, links: LinkPoses | None = None
) -> TransformStamped:
    """Look a transform up, mapping tree errors onto the wire's error codes."""
    try:
        t = tree.lookup(request.target_frame, request.source_frame)
    except UnknownFrameError as exc:
        raise ServiceError(ErrorCode.UNKNOWN_FRAME, str(exc)) from exc
    except (NotConnectedError, NoJointStatesError) as exc:
        raise ServiceError(ErrorCode.NOT_CONNECTED, str(exc)) from exc
    stamp = links.stamp if links is not None and links.stamp is not None else 0.0
    return TransformStamped(
        header=Header(frame_id=request.target_frame, stamp=stamp),
        child_frame_id=request.source_frame,
        transform=tf.to_transform(t),
    )


def setup(node: Node, fleet: FleetSpec, args: argparse.Namespace) -> None:
    """Serve the robot's frames: static ones, and its links moved by the joint states."""
    spec = load_robot(fleet.robot)
    joint_states = node.latest_subscriber(keys.JOINT_STATES, JointState)
    links = LinkPoses(kinematic_urdf(spec), joint_states.take)
    tree = FrameTree([*spec.frames, *camera_frames(fleet.world)], links=links)
    node.service(keys.FRAMES, FrameRequest, lambda req: handle(tree, req, links))


def main() -> int:
    """Entry point."""
    return run_node(keys.FRAMES, setup, description=__doc__ or "")


if __name__ == "__main__":
    sys.exit(main())

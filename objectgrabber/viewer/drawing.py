"""What the viewer draws where: robot links, world models, frames and goal key poses.

Scene paths (all under ``/objectgrabber``): ``robot/<link>`` (one node per link, placed in
``world``, its visuals under it), ``world/<model>`` (shapes and the model's frame),
``frames/<frame>`` (the generic gripper frame), ``camera/frustum`` and ``camera/cloud`` (the
depth camera's view and, on request, its point cloud) and ``goal/<pose>`` (the current
object_grabber goal: ``object`` with a translucent copy of the object, ``approach``, ``grasp``,
``depart``).
The camera looks at the work area from the front right, like ``grabber sim snapshot``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from objectgrabber import transforms as tf
from objectgrabber.transforms import Matrix
from objectgrabber.viewer import shapes
from objectgrabber.viewer.robot_model import RobotModel, Visual
from objectgrabber.viewer.scene import Scene
from objectgrabber.viewer.world_model import ModelShape
from robots.catalogue import BoxShape, ObjectSpec
from robots.world_file import CameraSpec

ROOT = "/objectgrabber"
#: The depth camera's frustum is drawn to this many times its distance to its target.
FRUSTUM_REACH = 1.3
#: Colour of the frustum's lines (RGBA).
FRUSTUM_COLOUR = (0.1, 0.6, 0.9, 1.0)
#: Width of a drawn point of the depth camera's cloud [m] (a pixel covers ~2 mm on the table;
#: the cloud keeps every 5th to 6th return).
CLOUD_POINT_SIZE = 0.005
#: Scene path of the point cloud.
CLOUD_PATH = f"{ROOT}/camera/cloud"
#: Camera position and the point it looks at, in ``world`` [m].
CAMERA_EYE = (1.25, -1.45, 1.5)
CAMERA_TARGET = (0.35, -0.05, 0.95)
#: Floor grid: centre (x, y) [m], width [m], line spacing [m], colour. It replaces meshcat's
#: 20 m grid, whose lines crossing behind the camera vanish in software-rendered pages.
FLOOR_GRID = ((0.4, 0.0), 2.4, 0.2, (0.6, 0.6, 0.58, 1.0))
#: Background gradient, top and bottom (RGB 0-1): a warm neutral grey, so that the bluish
#: greys of the robots (and of their links' default colour) stand out.
BACKGROUND = ((0.97, 0.97, 0.96), (0.84, 0.84, 0.82))
#: Axis length [m] of the frames drawn.
FRAME_LENGTH = {"gripper": 0.12, "model": 0.1, "goal": 0.08}
#: Marker colours of the goal's key poses (RGBA).
GOAL_COLOURS = {
    "object": (1.0, 0.55, 0.0, 1.0),
    "approach": (0.95, 0.85, 0.1, 1.0),
    "grasp": (0.85, 0.1, 0.85, 1.0),
    "depart": (0.1, 0.8, 0.85, 1.0),
}
#: Opacity of the goal's copy of the object.
GHOST_ALPHA = 0.35
GOAL_POSES = ("object", "approach", "grasp", "depart")


def _safe(name: str) -> str:
    return name.replace("/", "_") or "_"


def _visual_object(visual: Visual) -> shapes.SceneObject:
    if visual.shape == "mesh":
        assert visual.mesh is not None
        return shapes.mesh_file(visual.mesh, visual.rgba)
    if visual.shape == "box":
        return shapes.box(visual.size, visual.rgba)
    if visual.shape == "cylinder":
        return shapes.cylinder(visual.size[0], visual.size[1], visual.rgba)
    return shapes.sphere(visual.size[0], visual.rgba)


class Drawing:
    """Draws a fleet's scene on a :class:`Scene` and moves it as the fleet reports."""

    def __init__(
        self,
        scene: Scene,
        robot: RobotModel,
        world_shapes: Mapping[str, Sequence[ModelShape]],
        objects: Mapping[int, ObjectSpec] | None = None,
    ) -> None:
        self.scene = scene
        self.robot = robot
        self.world_shapes = dict(world_shapes)
        self.objects = dict(objects or {})
        self.models: set[str] = set()
        self._goal_object: int | None = None

    # ------------------------------------------------------------ setup

    def draw_setup(self) -> None:
        """Background and camera.

        meshcat's orbit controls turn about the scene origin, so the scene (our drawing and
        meshcat's world axes) is shifted by ``-CAMERA_TARGET`` and the camera placed relative
        to it.
        """
        top, bottom = BACKGROUND
        self.scene.set_property("/Background", "top_color", list(top))
        self.scene.set_property("/Background", "bottom_color", list(bottom))
        shift = np.eye(4)
        shift[:3, 3] = [-c for c in CAMERA_TARGET]
        for path in (ROOT, "/Axes"):
            self.scene.set_transform(path, shift)
        self.scene.set_visible("/Grid", False)
        centre, size, spacing, colour = FLOOR_GRID
        self.scene.set_object(f"{ROOT}/floor", shapes.grid(centre, size, spacing, colour))
        dx, dy, dz = (e - t for e, t in zip(CAMERA_EYE, CAMERA_TARGET, strict=True))
        # meshcat's camera sits in a frame turned +90 deg about x (three.js is y-up).
        self.scene.set_property("/Cameras/default/rotated/<object>", "position", [dx, dz, -dy])

    def draw_camera(self, camera: CameraSpec) -> None:
        """The depth camera's frustum: lines from its eye to the image's corners and the
        rectangle they reach, at :data:`FRUSTUM_REACH` times the distance to its target."""
        pose = tf.look_at(camera.eye, camera.target)
        depth = FRUSTUM_REACH * float(np.linalg.norm(np.subtract(camera.target, camera.eye)))
        half_w, half_h = camera.width / (2.0 * camera.focal), camera.height / (2.0 * camera.focal)
        corners = [
            pose[:3, :3] @ (depth * np.array([u, v, 1.0])) + pose[:3, 3]
            for u, v in ((-half_w, -half_h), (half_w, -half_h), (half_w, half_h), (-half_w, half_h))
        ]
        points: list[NDArray[np.float64]] = []
        for k, corner in enumerate(corners):
            points += [pose[:3, 3], corner, corner, corners[(k + 1) % 4]]
        self.scene.set_object(
            f"{ROOT}/camera/frustum", shapes.line_segments(np.array(points), FRUSTUM_COLOUR)
        )

    def draw_cloud(self, points: NDArray[np.float32], colours: NDArray[np.uint8]) -> int:
        """The depth camera's point cloud (``points`` N×3 [m] in ``world``, RGB 0-255 each)
        at :data:`CLOUD_PATH`, replacing the last one; returns its message's size [bytes]."""
        return self.scene.set_object(
            CLOUD_PATH, shapes.points(points, colours, CLOUD_POINT_SIZE), np.eye(4)
        )

    def draw_robot(self) -> int:
        """Every visual of the robot, at the joints' current values; returns how many."""
        for index, visual in enumerate(self.robot.visuals):
            path = f"{ROOT}/robot/{_safe(visual.link)}/visual_{index}"
            self.scene.set_object(path, _visual_object(visual), visual.origin)
        self._frame(f"{ROOT}/frames/generic_gripper_frame", FRAME_LENGTH["gripper"])
        self.move_robot(self.robot.link_poses())
        return len(self.robot.visuals)

    def _frame(self, path: str, length: float) -> None:
        for name, obj, pose in shapes.axis_boxes(length):
            self.scene.set_object(f"{path}/{name}", obj, pose)

    # ------------------------------------------------------------ updates

    def move_robot(self, link_poses: Mapping[str, Matrix]) -> None:
        """Place every link in ``world``; the generic gripper frame follows the tool link."""
        for link, pose in link_poses.items():
            self.scene.set_transform(f"{ROOT}/robot/{_safe(link)}", pose)
        tool = link_poses.get(self.robot.spec.arm.tool_link)
        if tool is not None:
            self.scene.set_transform(f"{ROOT}/frames/generic_gripper_frame", tool)

    def move_model(self, name: str, pose: Matrix) -> None:
        """Place model ``name`` in ``world``, drawing it first if it is new."""
        path = f"{ROOT}/world/{_safe(name)}"
        if name not in self.models:
            for index, shape in enumerate(self.world_shapes.get(name, ())):
                self.scene.set_object(f"{path}/shape_{index}", _model_object(shape), shape.pose)
            self._frame(f"{path}/frame", FRAME_LENGTH["model"])
            self.models.add(name)
        self.scene.set_transform(path, pose)

    def remove_model(self, name: str) -> None:
        """Remove a model that left the world."""
        if name in self.models:
            self.scene.delete(f"{ROOT}/world/{_safe(name)}")
            self.models.discard(name)

    def show_goal(self, object_id: int, poses: Mapping[str, Matrix]) -> None:
        """Show a goal's object pose and gripper key poses (``GOAL_POSES`` → pose in world)."""
        if self._goal_object is None:
            for name in GOAL_POSES:
                path = f"{ROOT}/goal/{name}"
                self._frame(path, FRAME_LENGTH["goal"])
                marker = shapes.sphere(0.012, GOAL_COLOURS[name])
                self.scene.set_object(f"{path}/marker", marker, np.eye(4))
        if object_id != self._goal_object:
            self.scene.delete(f"{ROOT}/goal/object/ghost")
            spec = self.objects.get(object_id)
            if spec is not None:
                self.scene.set_object(f"{ROOT}/goal/object/ghost", _ghost(spec), np.eye(4))
            self._goal_object = object_id
        for name in GOAL_POSES:
            if name in poses:
                self.scene.set_transform(f"{ROOT}/goal/{name}", poses[name])
        self.scene.set_visible(f"{ROOT}/goal", True)


def _model_object(shape: ModelShape) -> shapes.SceneObject:
    if shape.shape == "box":
        return shapes.box(shape.size, shape.rgba)
    return shapes.cylinder(shape.size[0], shape.size[1], shape.rgba)


def _ghost(spec: ObjectSpec) -> shapes.SceneObject:
    rgba = (*GOAL_COLOURS["object"][:3], GHOST_ALPHA)
    if isinstance(spec.shape, BoxShape):
        return shapes.box(spec.shape.size, rgba)
    return shapes.cylinder(spec.shape.radius, spec.shape.height, rgba)

"""In process, no simulator: the point cloud's checks, the finder's replies on synthetic scenes,
yaw folding, the 3D fit's residuals, the request handler's errors. (The process-level tests with
ground truth are in test_object_finder.py.)"""

from __future__ import annotations

import math

import numpy as np
import pytest

from objectgrabber.bus.errors import NoServiceError, ServiceError
from robots.catalogue import load_object_catalogue
from robots.spec import load_robot
from schemas.camera import CameraInfo, DepthImage, ImageHeader
from schemas.codes import ErrorCode, FindCode
from schemas.geometry import Header, Point, Pose, PoseStamped, Quaternion
from schemas.object_finder import FindRequest
from schemas.trajectory import JointState
from services.object_finder.cloud import point_cloud
from services.object_finder.config import load_config
from services.object_finder.errors import BadImageError, BlindCameraError
from services.object_finder.finder import ObjectFinder
from services.object_finder.handler import FindHandler
from services.object_finder.models import ObjectModel, Placement
from services.object_finder.refine import _box_terms, _round_terms
from services.object_finder.self_filter import SelfFilter

# looking straight down from 1.5 m (optical z = -world z, x = world x, y = -world y)
INFO = CameraInfo(
    64, 48, 50.0, 50.0, 32.0, 23.0, 0.001, 0.5, 4.0,
    PoseStamped(Pose(Point(0.8, 0.0, 1.5), Quaternion(1.0, 0.0, 0.0, 0.0)), Header()),
)  # fmt: skip


def image(depth: np.ndarray) -> DepthImage:
    return DepthImage(
        ImageHeader("camera_optical_frame", 0.0), 64, 48, depth.astype("<u2").tobytes()
    )


def test_an_image_without_returns_is_a_blind_camera() -> None:
    with pytest.raises(BlindCameraError, match="returns in 0 of 3072 pixels"):
        point_cloud(image(np.zeros((48, 64))), INFO)


def test_an_image_of_the_wrong_size_is_refused() -> None:
    bad = DepthImage(ImageHeader("camera_optical_frame", 0.0), 64, 48, b"\x00" * 10)
    with pytest.raises(BadImageError, match="expected 6144"):
        point_cloud(bad, INFO)


def test_the_floor_alone_has_no_surface_and_a_flat_top_has() -> None:
    finder = ObjectFinder(load_object_catalogue(), load_config())
    floor = point_cloud(image(np.full((48, 64), 1500)), INFO)  # every point at z = 0
    reply = finder.find(floor, 1000)
    assert reply.found_object_code == FindCode.OBJECT_NOT_FOUND
    assert "no horizontal surface" in reply.message and "3072 points" in reply.message
    u, v = np.meshgrid(np.arange(1000.0), np.arange(1000.0))
    top = np.column_stack([0.5 + u.ravel() * 6e-4, -0.3 + v.ravel() * 6e-4, np.full(u.size, 0.775)])
    surface = finder.find(top, 1002)
    assert surface.found_object_code == FindCode.OBJECT_FOUND
    assert surface.surface_ht == pytest.approx(0.775, abs=1e-6)
    assert "none matches a 0.2 × 0.035 × 0.035 box" in finder.find(top, 1000).message
    assert finder.find(top, 77).found_object_code == FindCode.OBJECT_CODE_NOT_RECOGNIZED


def test_the_surface_is_kept_for_the_same_view_until_the_table_moves() -> None:
    finder = ObjectFinder(load_object_catalogue(), load_config())
    u, v = np.meshgrid(np.arange(600.0), np.arange(600.0))
    xy = np.column_stack([0.5 + u.ravel() * 1e-3, -0.3 + v.ravel() * 1e-3])
    noise = np.random.default_rng(3).normal(0.0, 0.001, len(xy))

    def table(z: float, shift: float = 0.0) -> np.ndarray:
        return np.column_stack([xy[:, 0] + shift, xy[:, 1], z + noise])

    view = (0.8, 0.0, 1.5, 1.0, 0.0, 0.0, 0.0)
    assert finder.find(table(0.775), 1002, view=view).surface_ht == pytest.approx(0.775, abs=2e-4)
    kept = finder._kept
    assert kept is not None
    finder.find(table(0.775), 1002, view=view)
    assert finder._kept is kept  # the same view and table: not fitted again
    raised = finder.find(table(0.80), 1002, view=view)  # the table was raised: fitted anew
    assert raised.surface_ht == pytest.approx(0.80, abs=2e-4) and finder._kept is not kept
    kept = finder._kept
    moved = finder.find(table(0.80, shift=0.1), 1002, view=view)  # slid by a sixth of its size
    assert finder._kept is not kept
    assert moved.object_pose is not None
    assert moved.object_pose.pose.position.x == pytest.approx(0.8 + 0.1, abs=0.002)
    finder.find(table(0.80, shift=0.1), 1002, view=(*view[:6], 1e-3))  # another view: refit
    assert finder._kept is not None and finder._kept.key[0] != view


def test_yaw_is_folded_by_the_symmetry() -> None:
    catalogue = load_object_catalogue()
    block, can = ObjectModel(catalogue[1000]), ObjectModel(catalogue[1001])
    assert block.fold_yaw(math.radians(100)) == pytest.approx(math.radians(-80))
    assert block.fold_yaw(-math.pi / 2) == pytest.approx(-math.pi / 2)
    assert block.fold_yaw(math.pi / 2) == pytest.approx(-math.pi / 2)
    assert can.fold_yaw(1.2) == 0.0 and can.round
    assert block.describe() == "a 0.2 × 0.035 × 0.035 box"


@pytest.mark.parametrize("object_id", [1000, 1001])
def test_the_fit_terms_are_the_models_distances_and_their_slopes(object_id: int) -> None:
    """The 3D fit's flat residuals (a box's, a cylinder's) equal the model's signed distances
    and the depths of the seen-through points inside its footprint; their Jacobian, the
    residuals' finite differences."""
    model = ObjectModel(load_object_catalogue()[object_id])
    start = Placement(0.6, -0.1, 0.3)
    rng = np.random.default_rng(1)
    xyh = np.column_stack(
        [rng.uniform(0.45, 0.75, 600), rng.uniform(-0.25, 0.05, 600), rng.uniform(0, 0.14, 600)]
    )
    through = np.column_stack([rng.uniform(0.5, 0.7, 200), rng.uniform(-0.2, 0.0, 200)])
    terms = (_round_terms if model.round else _box_terms)(model, start, xyh, through)
    params = np.array([0.605, -0.098, 0.31][: 2 if model.round else 3])
    residuals, jacobian = terms(params)
    at = Placement(params[0], params[1], start.yaw if model.round else params[2])
    flat = np.column_stack([through, np.full(len(through), model.height / 2)])
    expected = np.concatenate(
        [
            model.signed_distance(model.local(xyh, at)),
            np.maximum(-model.footprint_distance(model.local(flat, at)), 0.0),
        ]
    )
    np.testing.assert_allclose(residuals, expected, atol=1e-12)
    steps = np.eye(len(params)) * 1e-7
    numeric = np.column_stack([(terms(params + e)[0] - terms(params - e)[0]) / 2e-7 for e in steps])
    np.testing.assert_allclose(jacobian, numeric, atol=1e-6)


class _Reply:
    def __init__(self, value: object) -> None:
        self.value = value

    def result(self) -> object:
        return self.value


class _Camera:
    """A camera client answering with ``value``, or raising it."""

    def __init__(self, value: object) -> None:
        self.value = value

    def call(self, request: object = None) -> object:
        if isinstance(self.value, Exception):
            raise self.value
        return self.value

    def request(self, request: object = None) -> _Reply:
        return _Reply(self.call(request))


class _JointStates:
    def __init__(self, states: list[JointState]) -> None:
        self.states = states

    def recent(self) -> list[JointState]:
        return self.states


def _handler(depth: object, states: list[JointState]) -> FindHandler:
    finder = ObjectFinder(load_object_catalogue(), load_config())
    robot = SelfFilter(load_robot("ur10"), 0.02)  # built lazily: never, here
    return FindHandler(finder, robot, _JointStates(states), _Camera(INFO), _Camera(depth))


def test_no_joint_state_yet_is_unavailable_and_the_handler_keeps_serving() -> None:
    """Before the executor's first joint_states the robot cannot be filtered out: the request
    is refused as unavailable (not answered without the self-filter), and the next one, once a
    joint state came, is answered."""
    states: list[JointState] = []
    handle = _handler(image(np.full((48, 64), 1500)), states)
    with pytest.raises(ServiceError) as refused:
        handle(FindRequest(1000))
    assert refused.value.code == ErrorCode.UNAVAILABLE
    assert "no joint_states arrived" in refused.value.message
    states.append(JointState(0.0, ["shoulder_pan_joint"], [0.0], [0.0]))
    reply = handle(FindRequest(1000))  # the floor alone: no surface, but an answer
    assert reply.found_object_code == FindCode.OBJECT_NOT_FOUND
    assert "no horizontal surface" in reply.message


@pytest.mark.parametrize(
    ("depth", "code"),
    [
        (image(np.zeros((48, 64))), ErrorCode.NO_DEPTH),
        (NoServiceError("grabber/ur10/camera/depth"), ErrorCode.UNAVAILABLE),
    ],
)
def test_a_blind_or_missing_camera_is_a_structured_error(depth: object, code: str) -> None:
    handle = _handler(depth, [JointState(0.0, [], [], [])])
    with pytest.raises(ServiceError) as refused:
        handle(FindRequest(1000))
    assert refused.value.code == code
    assert handle(FindRequest(77)).found_object_code == FindCode.OBJECT_CODE_NOT_RECOGNIZED

"""One live 3D view of a fleet: loads what to draw, serves it, and keeps it moving.

:class:`Viewer` reads the fleet file (robot and world), draws the robot from its derived URDF
and the world file's models, serves the page on ``127.0.0.1`` and then, at ``update_rate``
[Hz], moves the robot to the newest joint state, the models to their polled poses and shows
the current goal's key poses when object_grabber publishes them. Nothing is sent to the browser
for links or models that did not move. With ``cloud`` settings it also draws the depth camera's
point cloud, in its own thread: at start, when the page asks, and periodically if told, never
on every frame.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import numpy as np
import zenoh

from compose.fleet import FleetError, FleetSpec, load_fleet
from objectgrabber.frame_tree import FrameTree
from objectgrabber.transforms import Matrix
from objectgrabber.viewer import DEFAULT_PORT
from objectgrabber.viewer.cloud import Cloud, CloudSettings, CloudSource
from objectgrabber.viewer.drawing import Drawing
from objectgrabber.viewer.errors import ViewerCameraError, ViewerModelError
from objectgrabber.viewer.live import LiveFeed, Snapshot
from objectgrabber.viewer.page import index_html
from objectgrabber.viewer.robot_model import RobotModel
from objectgrabber.viewer.scene import Scene
from objectgrabber.viewer.web_server import ViewerServer
from objectgrabber.viewer.world_model import first_poses, load_world_spec, model_shapes
from robots.catalogue import CatalogueError, load_object_catalogue
from robots.spec import RobotSpecError, load_robot
from robots.urdf import derived_urdf
from schemas import keys
from schemas.codes import ActionCode, GoalStatus

log = logging.getLogger(__name__)

#: How often :meth:`Viewer.wait` looks for a stop request from a signal handler [s].
STOP_POLL = 0.1
#: Longest wait at close for a depth request under way [s].
CLOUD_JOIN = 3.0
#: Joint changes below this are not redrawn [rad or m]; pose changes below it neither [m].
EPSILON = 1e-5


def load_fleet_spec(fleet_file: str) -> FleetSpec:
    """The fleet file (a name in ``compose/`` or a path)."""
    try:
        return load_fleet(fleet_file)
    except FleetError as exc:
        raise ViewerModelError(str(exc)) from exc


class Viewer:
    """The live view of fleet ``fleet`` (keys ``grabber/<fleet>/``) described by ``spec``."""

    def __init__(
        self,
        session: zenoh.Session,
        fleet: str,
        spec: FleetSpec,
        *,
        port: int = DEFAULT_PORT,
        update_rate: float = 30.0,
        poll_rate: float = 5.0,
        cloud: CloudSettings | None = None,
    ) -> None:
        self.fleet = keys.check_name(fleet)
        self.spec = spec
        try:
            robot_spec = load_robot(spec.robot)
            self.robot = RobotModel(robot_spec, derived_urdf(spec.robot))
            objects = load_object_catalogue()
        except (RobotSpecError, CatalogueError) as exc:
            raise ViewerModelError(str(exc)) from exc
        self.world = load_world_spec(spec.world)
        self._period = 1.0 / max(update_rate, 1.0)
        title = f"objectgrabber view: {self.fleet}"
        on_cloud = None if cloud is None else self.request_cloud
        self.server = ViewerServer(index_html(self.fleet, title), self.status, port, on_cloud)
        self.drawing = Drawing(
            Scene(self.server.submit),
            self.robot,
            model_shapes(self.world),
            {oid: objects[oid] for oid in objects},
        )
        self.feed = LiveFeed(session, self.fleet, robot_spec.name, poll_rate)
        self._stop = threading.Event()
        self._stop_requested = False
        self._thread: threading.Thread | None = None
        self._failure: BaseException | None = None
        self._joints: np.ndarray | None = None
        self._models: dict[str, Matrix] = {}
        self._seen = (0, 0, 0)
        self._cloud = cloud
        self._cloud_source: CloudSource | None = None
        self._cloud_wanted = threading.Event()
        self._cloud_thread: threading.Thread | None = None
        self._cloud_lock = threading.Lock()
        self._cloud_state: dict[str, Any] = {"count": 0, "problem": None, "last": None}
        if cloud is not None:
            if self.world.camera is None:
                self._cloud_state["problem"] = (
                    f"world {spec.world!r} has no depth camera ([camera] in its world file): "
                    "no point cloud"
                )
                log.warning("viewer: %s", self._cloud_state["problem"])
            else:
                frames = FrameTree(robot_spec.frames)
                self._cloud_source = CloudSource(
                    session,
                    self.fleet,
                    lambda frame: frames.lookup("world", frame),
                    timeout=cloud.timeout,
                    most=cloud.most,
                )

    @property
    def url(self) -> str:
        """Where the view is served: ``http://127.0.0.1:PORT``."""
        return self.server.url

    def start(self) -> str:
        """Serve the page, draw the scene, follow the fleet; returns the URL."""
        self.server.start()
        self.drawing.draw_setup()
        if self.world.camera is not None:
            self.drawing.draw_camera(self.world.camera)
        waiting = self.robot.spec.arm
        self.robot.set_joints(waiting.joints, waiting.waiting_pose)  # where the executor starts
        count = self.drawing.draw_robot()
        for name, pose in first_poses(self.world).items():
            self.drawing.move_model(name, pose)
            self._models[name] = pose
        log.info("viewer: %d robot visuals, %d models drawn", count, len(self._models))
        self.feed.start()
        self._thread = threading.Thread(target=self._run, name="viewer-update", daemon=True)
        self._thread.start()
        if self._cloud_source is not None:
            self._cloud_wanted.set()  # the first cloud at start
            self._cloud_thread = threading.Thread(
                target=self._run_cloud, name="viewer-cloud", daemon=True
            )
            self._cloud_thread.start()
        return self.url

    def wait(self, timeout: float | None = None) -> bool:
        """Block until a stop (True) or ``timeout`` [s] (False); re-raise an update error."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            if self._stop_requested:
                self._stop.set()
            if self._stop.wait(STOP_POLL):
                break
            if deadline is not None and time.monotonic() >= deadline:
                return False
        if self._failure is not None:
            raise self._failure
        return True

    def stop(self) -> None:
        """Ask the update loop to end (from any thread)."""
        self._stop.set()

    def request_stop(self) -> None:
        """Ask :meth:`wait` to return; safe in a signal handler (it takes no lock, so a second
        signal arriving during the first cannot deadlock on the stop event's lock)."""
        self._stop_requested = True

    def close(self) -> None:
        """Stop following the fleet and serving (bounded)."""
        self._stop.set()
        self._cloud_wanted.set()
        if self._thread is not None:
            self._thread.join(5.0)
        if self._cloud_thread is not None and self._cloud is not None:
            # a depth request under way ends by its timeout; do not hold up a Ctrl-C for it
            self._cloud_thread.join(min(self._cloud.timeout + 1.0, CLOUD_JOIN))
        self.feed.close()
        self.server.close()

    # ------------------------------------------------------------ updates

    def _run(self) -> None:
        try:
            while not self._stop.wait(self._period):
                self.update(self.feed.snapshot())
        except BaseException as exc:
            log.exception("viewer: update loop failed")
            self._failure = exc
            self._stop.set()

    def update(self, snap: Snapshot) -> None:
        """Redraw what changed since the last snapshot."""
        joints_seen, models_seen, goal_seen = self._seen
        if snap.joints is not None and snap.joints_seq != joints_seen:
            q = np.asarray(snap.joints.position, dtype=float)
            if (
                self._joints is None
                or q.shape != self._joints.shape
                or (np.max(np.abs(q - self._joints)) > EPSILON)
            ):
                self.robot.set_joints(snap.joints.name, snap.joints.position)
                self.drawing.move_robot(self.robot.link_poses())
                self._joints = q
        if snap.models_seq != models_seen:
            for name, pose in snap.models.items():
                old = self._models.get(name)
                if old is None or np.max(np.abs(pose - old)) > EPSILON:
                    self.drawing.move_model(name, pose)
                    self._models[name] = pose
            for name in [n for n in self._models if n not in snap.models]:
                self.drawing.remove_model(name)
                del self._models[name]
        if snap.goal is not None and snap.goal_seq != goal_seen:
            self.drawing.show_goal(snap.goal.object_id, snap.goal.poses)
        self._seen = (snap.joints_seq, snap.models_seq, snap.goal_seq)

    # ------------------------------------------------------------ point cloud

    def request_cloud(self) -> tuple[bool, str]:
        """Ask for a new point cloud (any thread: the page's button); (accepted, why not)."""
        if self._cloud_source is None:
            return False, str(self._cloud_state["problem"] or "the point cloud is off")
        self._cloud_wanted.set()
        return True, "a new point cloud is on its way"

    def _run_cloud(self) -> None:
        every = None if self._cloud is None else self._cloud.every
        due: float | None = None
        while not self._stop.is_set():
            if self._cloud_wanted.is_set() or (due is not None and time.monotonic() >= due):
                self._cloud_wanted.clear()
                if self._stop.is_set():
                    break
                self.refresh_cloud()
                due = None if every is None else time.monotonic() + every
            else:
                self._cloud_wanted.wait(STOP_POLL)

    def refresh_cloud(self) -> Cloud | None:
        """Fetch one depth image and draw it as the point cloud; None (and the reason in the
        status) when the camera does not answer or its image is unusable."""
        if self._cloud_source is None:
            return None
        try:
            cloud = self._cloud_source.fetch()
        except ViewerCameraError as exc:
            if self._stop.is_set():  # closing: the request was cut short, nobody is looking
                log.debug("viewer: point cloud at close: %s", exc)
                return None
            with self._cloud_lock:
                changed = self._cloud_state["problem"] != str(exc)
                self._cloud_state["problem"] = str(exc)
            if changed:
                log.warning("viewer: point cloud: %s", exc)
            return None
        started = time.perf_counter()
        size = self.drawing.draw_cloud(cloud.points, cloud.colours)
        seconds = {**cloud.seconds, "encode": time.perf_counter() - started}
        with self._cloud_lock:
            self._cloud_state["count"] += 1
            self._cloud_state["problem"] = None
            self._cloud_state["last"] = {
                "points": len(cloud.points),
                "returns": cloud.returns,
                "step": cloud.step,
                "stamp": cloud.stamp,
                "heights": list(cloud.heights),
                "bytes": size,
                "seconds": seconds,
            }
        log.info(
            "viewer: point cloud of %d points (every %d of %d returns), %.0f kB, depth %.0f ms, "
            "deproject %.0f ms, encode %.0f ms",
            len(cloud.points),
            cloud.step,
            cloud.returns,
            size / 1000,
            1000 * seconds["depth"],
            1000 * seconds["deproject"],
            1000 * seconds["encode"],
        )
        return cloud

    def _cloud_status(self) -> tuple[str | None, dict[str, Any] | None]:
        """The status line of the point cloud and its figures (None, None when it is off)."""
        if self._cloud is None:
            return None, None
        with self._cloud_lock:
            state = {**self._cloud_state}
        last, problem = state["last"], state["problem"]
        if last is None:
            line = f"point cloud: {problem}" if problem else "point cloud: asking the camera…"
        else:
            ms = {k: round(1000 * v) for k, v in last["seconds"].items()}
            line = (
                f"point cloud #{state['count']}: {last['points']} points (every "
                f"{last['step']} of {last['returns']} returns), simulated time "
                f"{last['stamp']:.2f} s, {last['bytes'] / 1e6:.2f} MB; depth {ms['depth']} ms, "
                f"deproject {ms['deproject']} ms, encode {ms['encode']} ms"
            )
            if problem:
                line += f"; last request: {problem}"
        every = self._cloud.every
        line += " [c: refresh" + (f", every {every:g} s]" if every else "]")
        return line, state

    # ------------------------------------------------------------ status

    def status(self) -> dict[str, Any]:
        """The status shown on the page (and served as ``/status.json``)."""
        snap = self.feed.snapshot()
        lines = [f"fleet {self.fleet}: robot {self.spec.robot}, world {self.spec.world}"]
        if snap.joints is None:
            lines.append("joint states: none yet (is the fleet up?)")
        else:
            lines.append(
                f"joint states: {snap.joint_rate:.0f}/s, simulated time {snap.joints.stamp:.2f} s"
            )
        lines.append("models: " + (", ".join(sorted(snap.models)) or "none polled yet"))
        goal: dict[str, Any] | None = None
        if snap.goal is not None:
            status = snap.goal_status.get(snap.goal.goal_id, GoalStatus.UNKNOWN)
            action = _name(ActionCode, snap.goal.action_code)
            state = _name(GoalStatus, status)
            lines.append(
                f"goal {snap.goal.goal_id[:8]}: {action} object {snap.goal.object_id}: {state}"
            )
            goal = {
                "goal_id": snap.goal.goal_id,
                "action_code": snap.goal.action_code,
                "object_id": snap.goal.object_id,
                "status": int(status),
            }
        lines.extend(f"{what}: {text}" for what, text in sorted(snap.problems.items()))
        cloud_line, cloud = self._cloud_status()
        if cloud_line is not None:
            lines.append(cloud_line)
        return {
            "text": "\n".join(lines),
            "fleet": self.fleet,
            "robot": self.spec.robot,
            "clients": self.server.clients,
            "commands": self.server.commands,
            "joint_states_per_s": snap.joint_rate,
            "sim_time": None if snap.joints is None else snap.joints.stamp,
            "models": sorted(snap.models),
            "goal": goal,
            "problems": snap.problems,
            "cloud": cloud,
        }


def _name(enum: Any, value: int) -> str:
    try:
        return str(enum(value).name)
    except ValueError:
        return str(value)

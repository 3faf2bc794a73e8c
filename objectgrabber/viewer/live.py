"""The viewer's inputs from the bus: joint states, model poses, goal key poses and goal status.

Subscriptions only keep the newest message (Zenoh callbacks stay short). A poll thread asks the
simulator for every model's pose at ``poll_rate`` [Hz] (``sim/list_models`` every
``LIST_PERIOD`` s, ``sim/get_model_state`` per model) and turns key poses given in another frame
than ``world`` into ``world`` through the ``frames`` service. Failures (no executor, an unknown
model) are kept in :attr:`LiveFeed.problems` for the status line and logged when they change.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import zenoh

from objectgrabber import transforms as tf
from objectgrabber.bus.errors import BusError, ServiceError
from objectgrabber.bus.service import ServiceClient
from objectgrabber.bus.subscriber import Subscriber
from objectgrabber.transforms import Matrix
from schemas import keys
from schemas.action import StatusMessage
from schemas.codes import ErrorCode
from schemas.frames import FrameRequest
from schemas.geometry import Pose, PoseStamped, TransformStamped
from schemas.sim import Empty, ModelList, ModelName, ModelState
from schemas.trajectory import JointState
from schemas.viewer import GoalKeyPoses, key_poses_key

log = logging.getLogger(__name__)

#: Seconds between two ``list_models`` calls.
LIST_PERIOD = 2.0
#: Timeout of one simulator or frames query [s].
QUERY_TIMEOUT = 2.0
#: Frames the viewer takes as ``world`` itself.
WORLD_FRAMES = ("world",)


@dataclass
class GoalView:
    """A goal's key poses in ``world`` (``object``, ``approach``, ``grasp``, ``depart``)."""

    goal_id: str
    action_code: int
    object_id: int
    poses: dict[str, Matrix]


@dataclass
class Snapshot:
    """What the feed knows now; ``*_seq`` count updates so a reader sees what changed."""

    joints: JointState | None = None
    joints_seq: int = 0
    joint_rate: float = 0.0
    models: dict[str, Matrix] = field(default_factory=dict)
    models_seq: int = 0
    goal: GoalView | None = None
    goal_seq: int = 0
    goal_status: dict[str, int] = field(default_factory=dict)
    problems: dict[str, str] = field(default_factory=dict)


class LiveFeed:
    """Subscribes and polls for one fleet; :meth:`snapshot` returns a consistent copy."""

    def __init__(
        self,
        session: zenoh.Session,
        fleet: str,
        robot_model: str,
        poll_rate: float = 5.0,
    ) -> None:
        self.fleet = fleet
        self._session = session
        self._robot_model = robot_model
        self._period = 1.0 / max(poll_rate, 0.1)
        self._list = ServiceClient[ModelList](
            session, keys.sim_key(fleet, keys.LIST_MODELS), ModelList, timeout=QUERY_TIMEOUT
        )
        self._get = ServiceClient[ModelState](
            session, keys.sim_key(fleet, keys.GET_MODEL_STATE), ModelState, timeout=QUERY_TIMEOUT
        )
        self._frames = ServiceClient[TransformStamped](
            session, keys.service_key(fleet, keys.FRAMES), TransformStamped, timeout=QUERY_TIMEOUT
        )
        self._lock = threading.Lock()
        self._state = Snapshot()
        self._stamps: deque[float] = deque(maxlen=400)
        self._raw_goal: GoalKeyPoses | None = None
        self._raw_goal_seq = 0
        self._frame_cache: dict[str, Matrix] = {}
        self._stop = threading.Event()
        self._subs: list[Subscriber[Any]] = []
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------ lifecycle

    def start(self) -> None:
        """Subscribe and start polling."""
        s, fleet, problem = self._session, self.fleet, self._undecodable
        status_key = keys.action_key(keys.service_key(fleet, keys.OBJECT_GRABBER), keys.STATUS)
        self._subs = [
            Subscriber(
                s, keys.service_key(fleet, keys.JOINT_STATES), JointState, self._on_joints, problem
            ),
            Subscriber(s, key_poses_key(fleet), GoalKeyPoses, self._on_key_poses, problem),
            Subscriber(s, status_key, StatusMessage, self._on_status, problem),
        ]
        self._thread = threading.Thread(target=self._poll, name="viewer-poll", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop polling (bounded) and undeclare the subscribers."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(QUERY_TIMEOUT * 2 + 1.0)
        for sub in self._subs:
            sub.close()
        self._subs = []

    def snapshot(self) -> Snapshot:
        """A copy of what the feed knows now."""
        with self._lock:
            s = self._state
            now = time.monotonic()
            recent = [t for t in self._stamps if now - t <= 1.0]
            return Snapshot(
                s.joints,
                s.joints_seq,
                float(len(recent)),
                dict(s.models),
                s.models_seq,
                s.goal,
                s.goal_seq,
                dict(s.goal_status),
                dict(s.problems),
            )

    # ------------------------------------------------------------ subscriptions

    def _undecodable(self, key: str, exc: Exception) -> None:
        self._problem(key, f"undecodable message: {exc}")

    def _on_joints(self, msg: JointState) -> None:
        with self._lock:
            self._state.joints = msg
            self._state.joints_seq += 1
            self._stamps.append(time.monotonic())

    def _on_key_poses(self, msg: GoalKeyPoses) -> None:
        with self._lock:
            self._raw_goal = msg
            self._raw_goal_seq += 1

    def _on_status(self, msg: StatusMessage) -> None:
        with self._lock:
            for entry in msg.status_list:
                self._state.goal_status[entry.goal_id] = entry.status

    # ------------------------------------------------------------ polling

    def _problem(self, what: str, text: str | None) -> None:
        with self._lock:
            old = self._state.problems.get(what)
            if text is None:
                self._state.problems.pop(what, None)
            else:
                self._state.problems[what] = text
        if text != old:
            if text is None:
                log.info("viewer: %s: ok again", what)
            else:
                log.warning("viewer: %s: %s", what, text)

    def _poll(self) -> None:
        names: list[str] = []
        listed = 0.0
        goal_seen = 0
        while not self._stop.is_set():
            started = time.monotonic()
            try:
                if not names or started - listed >= LIST_PERIOD:
                    models = self._list.call(Empty()).models
                    names = [n for n in models if n != self._robot_model]
                    listed = started
                found: dict[str, Matrix] = {}
                for name in names:
                    try:
                        found[name] = tf.from_pose(self._model_pose(name))
                    except ServiceError as exc:
                        if exc.code != ErrorCode.UNKNOWN_MODEL:
                            raise
                        listed = 0.0  # deleted since the last listing: list again
                with self._lock:
                    self._state.models = found
                    self._state.models_seq += 1
                self._problem("simulator", None)
            except BusError as exc:
                self._problem("simulator", str(exc))
            with self._lock:
                raw, seq = self._raw_goal, self._raw_goal_seq
            if raw is not None and seq != goal_seen:
                goal_seen = seq
                self._convert_goal(raw)
            self._stop.wait(max(0.0, self._period - (time.monotonic() - started)))

    def _model_pose(self, name: str) -> Pose:
        return self._get.call(ModelName(name)).pose

    def _in_world(self, pose: PoseStamped) -> Matrix:
        frame = pose.header.frame_id
        local = tf.from_pose(pose.pose)
        if frame in WORLD_FRAMES:
            return local
        if frame not in self._frame_cache:
            reply = self._frames.call(FrameRequest("world", frame))
            t = reply.transform
            self._frame_cache[frame] = tf.make(t.translation.as_list(), t.rotation.as_list())
        return self._frame_cache[frame] @ local

    def _convert_goal(self, raw: GoalKeyPoses) -> None:
        try:
            world_poses = {
                "object": self._in_world(raw.object_pose),
                "approach": self._in_world(raw.approach),
                "grasp": self._in_world(raw.grasp),
                "depart": self._in_world(raw.depart),
            }
        except BusError as exc:
            self._problem("key poses", f"cannot express them in world: {exc}")
            return
        self._problem("key poses", None)
        with self._lock:
            self._state.goal = GoalView(raw.goal_id, raw.action_code, raw.object_id, world_poses)
            self._state.goal_seq += 1

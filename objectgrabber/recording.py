"""Pictures of what the robot did: scene snapshots at the key stages of a pick-and-place and a
plot of the executed joint positions and velocities against their limits.

Snapshots come from the executor's camera (``sim/snapshot``), taken when the object grabber's
feedback says a stage began: ``grasp`` (the gripper at the object), ``depart`` (grasped, about
to lift), ``release`` (the object at its drop-off pose) and the end of each task; the arm is
still at those moments. The plot is drawn from ``joint_states`` with matplotlib.
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import zenoh

from objectgrabber.bus.subscriber import Subscriber
from objectgrabber.sdk.sim import SimClient
from robots.spec import load_robot
from schemas import keys
from schemas.action import FeedbackMessage
from schemas.object_grabber import ObjectGrabberFeedback
from schemas.sim import Snapshot
from schemas.trajectory import JointState

#: Stage that begins → the name of the picture taken then.
PICTURES = {
    "approach": "approach",
    "descend": "above",
    "grasp": "grasp",
    "depart": "depart",
    "place": "above-dropoff",
    "release": "dropoff",
    "done": "done",
}


@dataclass
class RunRecording:
    """The files a recording wrote."""

    snapshots: list[Path] = field(default_factory=list)
    plot: Path | None = None


class RunRecorder:
    """Records one run of a fleet into ``out_dir`` (call :meth:`finish` at the end)."""

    def __init__(self, session: zenoh.Session, fleet: str, robot: str, out_dir: Path) -> None:
        self.out_dir = out_dir
        out_dir.mkdir(parents=True, exist_ok=True)
        self._robot = robot
        self._sim = SimClient(session, fleet, timeout=20.0)
        self._states: list[JointState] = []
        self._lock = threading.Lock()
        self._jobs: queue.Queue[str | None] = queue.Queue()
        self._recording = RunRecording()
        self._count = 0
        self._last_stage = ""
        self._worker = threading.Thread(target=self._snap_loop, name="recorder", daemon=True)
        self._worker.start()
        grabber = keys.service_key(fleet, keys.OBJECT_GRABBER)
        self._subs: list[Subscriber[Any]] = [
            Subscriber(
                session, keys.feedback_key(grabber, "*"), FeedbackMessage, self._on_feedback
            ),
            Subscriber(
                session, keys.service_key(fleet, keys.JOINT_STATES), JointState, self._on_js
            ),
        ]

    def _on_feedback(self, msg: FeedbackMessage) -> None:
        feedback = msgspec.convert(msg.feedback, ObjectGrabberFeedback)
        if feedback.stage != self._last_stage and feedback.stage in PICTURES:
            self._jobs.put(PICTURES[feedback.stage])
        self._last_stage = feedback.stage

    def _on_js(self, state: JointState) -> None:
        with self._lock:
            self._states.append(state)

    def snapshot(self, name: str) -> None:
        """Take a picture now (queued; files are numbered in order)."""
        self._jobs.put(name)

    def _snap_loop(self) -> None:
        while (name := self._jobs.get()) is not None:
            self._count += 1
            path = self.out_dir / f"{self._count:02d}-{name}.png"
            path.write_bytes(self._sim.snapshot(Snapshot(800, 600)))
            self._recording.snapshots.append(path)

    def finish(self) -> RunRecording:
        """Stop recording, wait for pending pictures, draw the joint plot."""
        for sub in self._subs:
            sub.close()
        self._jobs.put(None)
        self._worker.join(60.0)
        with self._lock:
            states = list(self._states)
        if states:
            self._recording.plot = plot_joints(states, self._robot, self.out_dir / "joints.png")
        return self._recording


#: Smallest vertical span of a joint's position panel [rad]: a joint that barely moves (0.8 mrad)
#: is drawn as the flat line it is, not as a full-height move.
MIN_POSITION_SPAN = 0.1


def position_span(q: list[float], min_span: float = MIN_POSITION_SPAN) -> tuple[float, float]:
    """The y range [rad] of a position panel: the data with 5 % margins, at least ``min_span``
    [rad] tall, centred on the data."""
    lo, hi = min(q), max(q)
    margin = 0.05 * (hi - lo)
    lo, hi = lo - margin, hi + margin
    if hi - lo < min_span:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - 0.5 * min_span, mid + 0.5 * min_span
    return lo, hi


def plot_joints(states: list[JointState], robot: str, path: Path) -> Path:
    """Executed joint positions [rad] and velocities [rad/s] against the limits, one row per
    joint."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    arm = load_robot(robot).arm
    n = len(arm.joints)
    t = [s.stamp - states[0].stamp for s in states]
    fig, axes = plt.subplots(n, 2, figsize=(11, 1.6 * n + 1), sharex=True, squeeze=False)
    for j, name in enumerate(arm.joints):
        q = [s.position[j] for s in states]
        v = [s.velocity[j] for s in states]
        axes[j][0].plot(t, q, color="tab:blue", lw=1.2)
        axes[j][0].set_ylabel(name.replace("_joint", ""), fontsize=8)
        axes[j][0].set_ylim(*position_span(q))
        axes[j][1].plot(t, v, color="tab:orange", lw=1.2)
        limit = arm.velocity_limits[j]
        for sign in (-1, 1):
            axes[j][1].axhline(sign * limit, color="tab:red", ls="--", lw=0.8)
        axes[j][1].set_ylim(-1.15 * limit, 1.15 * limit)
    axes[0][0].set_title("position [rad]")
    axes[0][1].set_title("velocity [rad/s] (dashed: limits)")
    axes[-1][0].set_xlabel("simulated time [s]")
    axes[-1][1].set_xlabel("simulated time [s]")
    fig.suptitle(f"{robot}: executed joint trajectories")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path

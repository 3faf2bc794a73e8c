"""Two cells side by side: a fault in one must not disturb the other's running task.

Cell B's supervisor starts the shared router; cell A's services reach it through a router of
their own linked to it (``[router] peers``), as a cell on another machine would. Both cells run
the example task back and forth; while both arms move, cell A's executor is killed (SIGKILL),
then, in a second round, cell A's router is frozen (SIGSTOP: every link of cell A to the shared
router goes silent at once, as a cut cable does). Each time cell B must go on: the cycle under
way at the fault and two more end with the block where it was asked (read from B's own
simulator), and B keeps answering its queries; cell A's task fails.
"""

from __future__ import annotations

import math
import os
import re
import secrets
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import zenoh
from test_supervisor import PARAMS_AND_FRAMES  # a fleet of two light services

from compose.process import spawn, stop_group
from compose.testing import Fleet, FleetStartError, free_endpoint, wait_all_ready
from objectgrabber.bus.errors import BusError
from objectgrabber.bus.session import open_client
from objectgrabber.example_task import PICK, PLACE
from objectgrabber.sdk import ObjectGrabber, SimClient
from objectgrabber.sdk.sim import HardwareClient
from schemas.geometry import PoseStamped
from schemas.object_grabber import ObjectGrabberFeedback

ROOT = Path(__file__).resolve().parent.parent
TASK_TIMEOUT = 120.0  # [s] the longest a cell's task may take here, under load


@dataclass
class Task:
    """The example task back and forth in a thread (grab at ``pick``, drop off at ``place``,
    then the other way), each cycle checked in the cell's simulator, until :meth:`stop` or an
    error. ``moving`` is set at the first feedback of a moving arm."""

    session: zenoh.Session
    fleet: str
    pick: PoseStamped
    place: PoseStamped
    moving: threading.Event = field(default_factory=threading.Event)
    cycles: int = 0  # good cycles so far
    error: BaseException | None = None
    thread: threading.Thread | None = None
    _stop: threading.Event = field(default_factory=threading.Event)

    def start(self) -> Task:
        self.thread = threading.Thread(target=self._run, name="cell-task", daemon=True)
        self.thread.start()
        return self

    def _on_feedback(self, fb: ObjectGrabberFeedback) -> None:
        if fb.stage not in ("", "open"):  # the arm is on its way
            self.moving.set()

    def _run(self) -> None:
        grabber = ObjectGrabber(self.session, self.fleet, self._on_feedback, TASK_TIMEOUT)
        try:
            while not self._stop.is_set():
                grabber.grab(1000, self.pick)
                grabber.dropoff(1000, self.place)
                block_at(self.session, self.fleet, self.place)
                self.cycles += 1
                self.pick, self.place = self.place, self.pick
        except BaseException as exc:  # reported by the test's assertions
            self.error = exc

    def stop(self, timeout: float = TASK_TIMEOUT) -> None:
        """Stop after the cycle under way; wait (bounded) for the thread."""
        self._stop.set()
        assert self.thread is not None
        self.thread.join(timeout)
        assert not self.thread.is_alive(), f"{self.fleet}: task still running after {timeout:g} s"


def peered_fleet_file(folder: Path, peer: str) -> Path:
    """compose/ur10.toml whose router (the one its supervisor starts) links to ``peer``."""
    text = (ROOT / "compose" / "ur10.toml").read_text()
    text = re.sub(r"^\[router\]$", f'[router]\npeers = ["{peer}"]', text, count=1, flags=re.M)
    path = folder / "cell_a.toml"
    path.write_text(text)
    return path


def wait_for(predicate: Callable[[], object], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"{what} not within {timeout:g} s"
        time.sleep(0.02)


def router_up(endpoint: str) -> bool:
    try:
        open_client([endpoint]).close()
    except BusError:
        return False
    return True


def block_at(session: zenoh.Session, fleet: str, goal: PoseStamped) -> None:
    """The block rests at ``goal`` in ``fleet``'s simulator (1 cm, 3°; half-turn symmetric)."""
    pose = SimClient(session, fleet, timeout=5).get_model_state("toy_block")
    p, q = pose.position, pose.orientation
    g = goal.pose.position
    assert math.dist((p.x, p.y, p.z), (g.x, g.y, g.z)) < 0.01, (pose, goal)
    yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
    gq = goal.pose.orientation
    goal_yaw = math.atan2(2 * (gq.w * gq.z + gq.x * gq.y), 1 - 2 * (gq.y**2 + gq.z**2))
    error = abs((yaw - goal_yaw + math.pi / 2) % math.pi - math.pi / 2)
    assert error < math.radians(3), f"block yaw {yaw:.3f} rad, asked {goal_yaw:.3f}"


def keeps_answering(session: zenoh.Session, fleet: str, n: int = 20) -> None:
    """``n`` hardware-state queries in a row, each answered within its 5 s timeout."""
    hw = HardwareClient(session, fleet, timeout=5)
    for _ in range(n):
        hw.state()


@contextmanager
def two_cells(tmp: Path) -> Iterator[tuple[Fleet, Fleet]]:
    """Cells ``<tag>a`` (behind its own router) and ``<tag>b`` (owning the shared router)."""
    tag = f"cells{os.getpid() % 10000}{secrets.token_hex(2)}"
    shared = free_endpoint()
    b = Fleet(
        "ur10",
        name=f"{tag}b",
        endpoint=shared,
        overrides={"executor.rate": "max"},
        run_dir=tmp / "runs",
        ready_timeout=150.0,
    )
    a = Fleet(
        str(peered_fleet_file(tmp, shared)),
        name=f"{tag}a",
        endpoint=free_endpoint(),
        overrides={"executor.rate": "max"},
        run_dir=tmp / "runs",
        ready_timeout=150.0,
    )
    with ExitStack() as stack:
        stack.callback(b.stop)
        b.launch()
        wait_for(lambda: router_up(shared), 30, "the shared router")
        stack.callback(a.stop)
        a.launch()
        wait_all_ready(a, b)
        yield a, b


@pytest.mark.slow
@pytest.mark.timeout(420)
def test_a_fault_in_one_cell_leaves_the_other_cells_task_alone(tmp_path: Path) -> None:
    with two_cells(tmp_path) as (a, b), ExitStack() as stack:
        sa = open_client([a.endpoint])
        stack.callback(sa.close)
        sb = open_client([b.endpoint])  # the shared router
        stack.callback(sb.close)
        # A's own router is reachable through the shared one: the link the second fault cuts.
        keeps_answering(sb, a.name, 3)

        # 1. A's executor killed while both cells move.
        task_a = Task(sa, a.name, PICK, PLACE).start()
        task_b = Task(sb, b.name, PICK, PLACE).start()
        wait_for(lambda: task_a.moving.is_set() and task_b.moving.is_set(), 90, "both tasks")
        os.kill(a.pids()["executor"], signal.SIGKILL)
        at_fault = task_b.cycles
        wait_for(lambda: task_b.cycles >= at_fault + 2 or task_b.error, TASK_TIMEOUT, "B's cycles")
        task_b.stop()
        assert task_b.error is None, repr(task_b.error)  # every cycle checked in B's simulator
        keeps_answering(sb, b.name)
        task_a.stop()
        assert task_a.error is not None, "cell A's tasks went on without its executor"
        print(
            f"\nB: {task_b.cycles} cycles, {at_fault} before A's executor was killed; "
            f"A: {task_a.error!r}"
        )

        # 2. A's link to the shared router cut while both cells move.
        a.wait_state("executor", "ready", 60)  # restarted by A's supervisor, world as new
        router_a = a.router_pid
        assert router_a is not None
        task_a = Task(sa, a.name, PICK, PLACE).start()
        task_b = Task(sb, b.name, task_b.pick, task_b.place).start()  # where B's block is
        wait_for(lambda: task_a.moving.is_set() and task_b.moving.is_set(), 90, "both tasks")
        os.kill(router_a, signal.SIGSTOP)
        stack.callback(os.kill, router_a, signal.SIGCONT)  # before the sessions close
        at_fault = task_b.cycles
        wait_for(lambda: task_b.cycles >= at_fault + 2 or task_b.error, TASK_TIMEOUT, "B's cycles")
        task_b.stop()
        assert task_b.error is None, repr(task_b.error)
        keeps_answering(sb, b.name)
        with pytest.raises(BusError):  # A is out of reach
            keeps_answering(sb, a.name, 1)
        os.kill(router_a, signal.SIGCONT)
        task_a.stop()  # A's own task may end either way once its router runs again
        print(f"B: {task_b.cycles} cycles, {at_fault} before A's link was cut; A: {task_a.error!r}")


def test_a_cell_name_is_refused_on_another_machines_linked_router(tmp_path: Path) -> None:
    """Cell names are factory-wide: the supervisor's token reaches every linked router."""
    path = tmp_path / "pf.toml"
    path.write_text(PARAMS_AND_FRAMES)
    first, second = free_endpoint(), free_endpoint()
    with ExitStack() as stack:
        for listen, peers in ((first, []), (second, ["--peer", first])):
            router = spawn(
                [sys.executable, "-m", "compose.router", "--listen", listen, *peers],
                stdout=subprocess.DEVNULL,
            )
            stack.callback(stop_group, router)
            wait_for(lambda ep=listen: router_up(ep), 30, f"router {listen}")  # type: ignore[misc]
        name = f"dup{os.getpid() % 10000}{secrets.token_hex(2)}"
        stack.enter_context(Fleet(str(path), name=name, endpoint=first, run_dir=tmp_path / "m1"))
        twin = Fleet(str(path), name=name, endpoint=second, run_dir=tmp_path / "m2")
        with pytest.raises(FleetStartError, match=f"another supervisor of fleet '{name}'"):
            twin.start()

"""The executor's simulation thread: steps the world at a chosen rate and publishes its state.

``rate`` is the simulated-time speed: 1.0 real time, ``inf`` as fast as the machine can, or any
factor. At ``inf`` ("max") the loop runs flat out only while something moves (a trajectory, the
fingers, an arm joint, a model settling) and for :data:`IDLE_AFTER` of simulated time after; a
world at rest advances at real time. At any rate a world at rest *coasts*
(:meth:`SimWorld.coast`): its clock advances with the wall clock (times the rate) without physics
steps, which would change nothing, until something is changed from outside (a trajectory, a
gripper command, a model moved or spawned, a reset), which wakes the loop at once.

While something moves, ``joint_states`` and ``clock`` go out every :data:`STATE_PERIOD` of
simulated time, but never more than :data:`MAX_STATE_RATE` messages per wall-clock second (so at
``--rate max`` the simulated-time rate of the messages drops while the wall-clock rate stays
bounded). At rest they go out every :data:`REST_STATE_PERIOD` of wall-clock time, with the same
joint state and the running clock; the loop sleeps in between, so an idle fleet costs little
CPU. The first step after a change is published at once and the full rate resumes with it.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable

from services.executor.between_steps import BetweenSteps
from services.executor.world import SimWorld

log = logging.getLogger(__name__)

#: Simulated time between state messages [s] (120 Hz of simulated time).
STATE_PERIOD = 1.0 / 120.0
#: Most state messages per wall-clock second.
MAX_STATE_RATE = 250.0
#: Wall-clock time between state messages while the world is at rest [s] (10 Hz).
REST_STATE_PERIOD = 0.1
#: Physics steps per chunk taken under the world's lock: one when paced (a trajectory starts
#: and ends within a step of being asked), a few when running flat out (less overhead; 8 were
#: no faster in process than 4, within the runs' spread, and the fleet's query p99 at
#: --rate max looked worse with them: 7.5-22 ms in six runs at load 2-3, against 5.5-12 ms
#: with 4 in three).
CHUNK_PACED = 1
CHUNK_MAX = 4
#: Simulated time a "max" loop keeps running flat out after the world came to rest, and any
#: loop keeps stepping the physics before it coasts [s].
IDLE_AFTER = 0.25
#: How far a paced loop may fall behind its rate before it gives the lag up [s, wall clock].
#: A loop that was held up (a slow step, a snapshot, a busy machine) does not sprint to catch
#: up: simulated time then never runs faster than the rate, so a client's latency costs the
#: same simulated time as it costs wall-clock time (as Gazebo's real-time factor drops below 1).
MAX_LAG = 0.01


def parse_rate(text: str) -> float:
    """``realtime`` → 1, ``max`` → inf, or a positive factor."""
    if text == "realtime":
        return 1.0
    if text == "max":
        return math.inf
    value = float(text)
    if not value > 0:
        raise ValueError(f"rate must be 'realtime', 'max' or a positive factor, got {text!r}")
    return value


class SimLoop:
    """Runs the world on its own thread; ``publish_state`` is called at the state cadence."""

    def __init__(
        self,
        world: SimWorld,
        rate: float,
        publish_state: Callable[[], object],
        publish_slow: Callable[[], None],
    ) -> None:
        self.world = world
        self.rate = rate
        self._publish_state = publish_state
        self._publish_slow = publish_slow
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sim-loop", daemon=True)
        #: Queries run here between two steps while the loop runs flat out (:meth:`dispatch`).
        self.between_steps = BetweenSteps()
        self.steps = 0
        self.wall_started = 0.0
        self._sim_started = 0.0

    def start(self) -> None:
        """Start stepping."""
        self.wall_started = time.monotonic()
        self._sim_started = self.world.sim_time
        self._thread.start()

    def stop(self) -> None:
        """Stop stepping (bounded wait for the thread)."""
        self._stop.set()
        self.world.changed.set()  # wakes a resting loop
        self._thread.join(5.0)

    close = stop

    def _run(self) -> None:
        wall0 = time.monotonic()
        sim0 = self.world.sim_time
        last_state_sim = -math.inf
        last_state_wall = -math.inf
        last_slow_wall = -math.inf
        last_busy = sim0
        paced_rate = self.rate
        min_wall = 1.0 / MAX_STATE_RATE
        resting = False
        seen = self.world.revision
        world = self.world
        changed = world.changed
        between = self.between_steps
        run_pending, step, busy = between.run_pending, world.step, world.busy  # (bound once)
        try:
            while not self._stop.is_set():
                flat_out = not math.isfinite(paced_rate)  # (never at rest)
                if flat_out != between.active:
                    between.set_active(flat_out)
                if resting:
                    # Asleep until the next rest publication or a change from outside; then
                    # the clock catches up with the wall clock (times the rate) in one coast.
                    changed.wait(max(0.0, last_state_wall + REST_STATE_PERIOD - time.monotonic()))
                    changed.clear()  # before reading the revision: a later change sets it again
                    now_wall = time.monotonic()
                    behind = sim0 + (now_wall - wall0) * paced_rate - self.world.sim_time
                    if behind >= self.world.dt:
                        self.world.coast(int(behind / self.world.dt))
                    now_sim = self.world.sim_time
                    revision = self.world.revision
                    if revision == seen:
                        if now_wall - last_state_wall >= REST_STATE_PERIOD - 1e-3:
                            self._publish_state()
                            last_state_sim, last_state_wall = now_sim, now_wall
                            self._publish_slow()
                            last_slow_wall = now_wall
                        continue
                    # woken: step from here, and publish that step at once (even within
                    # 1 / MAX_STATE_RATE of the last rest publication)
                    resting, seen, last_busy = False, revision, now_sim
                    last_state_sim = last_state_wall = -math.inf
                chunk = CHUNK_MAX if flat_out else CHUNK_PACED
                now_sim = step(chunk, run_pending)
                self.steps += chunk  # physics steps taken (coasting takes none)
                now_wall = time.monotonic()
                if now_sim - last_state_sim >= STATE_PERIOD - 1e-9 and (
                    now_wall - last_state_wall >= min_wall
                ):
                    self._publish_state()
                    last_state_sim, last_state_wall = now_sim, now_wall
                if now_wall - last_slow_wall >= 1.0 / 30.0:
                    self._publish_slow()
                    last_slow_wall = now_wall
                revision = world.revision
                if revision != seen or busy():
                    last_busy, seen = now_sim, revision
                resting = now_sim - last_busy > IDLE_AFTER
                rate = self.rate
                if not math.isfinite(rate) and resting:
                    rate = 1.0  # at rest: real time
                if math.isfinite(rate):
                    if rate != paced_rate:  # (re)start pacing from here
                        wall0, sim0, paced_rate = now_wall, now_sim, rate
                    ahead = (now_sim - sim0) / rate - (now_wall - wall0)
                    if ahead > 0 and not resting:
                        self._stop.wait(ahead)
                    elif ahead < -MAX_LAG:  # held up: give the lag up rather than sprint
                        wall0 = now_wall - (now_sim - sim0) / rate
                else:
                    # No yield here: the world lock hands itself to waiting queries between
                    # steps, and the interpreter's switch interval gives them the GIL; a
                    # sleep(0) per chunk gave the core away to other processes on a loaded
                    # machine (82 µs per call measured, for 4 steps of ~50 µs).
                    paced_rate = math.inf
        except Exception:
            log.exception("simulation loop failed")
            raise
        finally:
            between.set_active(False)  # what is queued runs now, what comes runs at once

    def dispatch(self, work: Callable[[], None]) -> None:
        """Run ``work`` (a query's handling) on this loop's thread between two physics steps
        while it runs flat out, else at once on the caller's thread (:class:`BetweenSteps`)."""
        self.between_steps.dispatch(work)

    def speed(self) -> float:
        """Simulated seconds per wall-clock second since the start."""
        wall = time.monotonic() - self.wall_started
        return (self.world.sim_time - self._sim_started) / wall if wall > 0 else 0.0

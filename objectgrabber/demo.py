"""The demo: start a fleet, run the example client, report what happened, stop the fleet.

The report has each step's return code, the cycle time in simulated and in wall-clock seconds
and the block's final pose error, read back from the simulator (the block is symmetric under a
half turn about its z axis, so a yaw error of 180° is none).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from compose.fleet import load_fleet
from compose.runfolder import run_root
from compose.testing import Fleet
from objectgrabber import transforms as tf
from objectgrabber.bus.errors import BusTimeoutError
from objectgrabber.bus.session import default_endpoints, open_client
from objectgrabber.bus.subscriber import Subscriber
from objectgrabber.example_task import PLACE
from objectgrabber.recording import RunRecorder, RunRecording
from objectgrabber.sdk.sim import SimClient
from schemas import keys
from schemas.trajectory import Clock


class DemoError(Exception):
    """The demo could not run (the fleet did not start, the client crashed)."""


@dataclass
class DemoReport:
    """What a demo run did."""

    fleet: str
    steps: list[dict[str, Any]] = field(default_factory=list)
    sim_time: float = 0.0
    wall_time: float = 0.0
    position_error: float = math.nan
    yaw_error: float = math.nan
    client_exit: int = 0
    recording: RunRecording | None = None

    @property
    def ok(self) -> bool:
        """The client succeeded and the block lies at the drop-off pose (1 cm, 3°)."""
        return (
            self.client_exit == 0
            and self.position_error <= 0.01
            and self.yaw_error <= math.radians(3.0)
        )

    def lines(self) -> list[str]:
        """The human-readable summary."""
        out = [f"demo on fleet {self.fleet}:"]
        for step in self.steps:
            name = step.get("name", "SUCCESS" if step["return_code"] == 0 else "FAILED")
            out.append(f"  {step['step']:<26} return_code {step['return_code']} ({name})")
        out.append(
            f"  cycle time               {self.sim_time:.2f} s simulated, "
            f"{self.wall_time:.2f} s wall clock"
        )
        out.append(
            f"  block final pose error   {self.position_error * 1000:.1f} mm, "
            f"{math.degrees(self.yaw_error):.2f} deg (read from the simulator)"
        )
        if self.recording is not None:
            files = [*self.recording.snapshots, *filter(None, [self.recording.plot])]
            folder = files[0].parent if files else "?"
            out.append(f"  recorded                 {len(files)} pictures in {folder}/")
        out.append("  result                   " + ("OK" if self.ok else "FAILED"))
        return out


#: A clock message younger than this is the simulated time now [s, wall clock]: a moving world
#: publishes every ≤ 8 ms of wall-clock time, a world at rest every 0.1 s.
CLOCK_FRESH = 0.02


class SimClock:
    """The latest simulated time from ``grabber/<fleet>/clock``."""

    def __init__(self, session: zenoh.Session, fleet: str) -> None:
        self._received = -math.inf  # when the latest message arrived [s, monotonic]
        self._sub = Subscriber(session, keys.service_key(fleet, keys.CLOCK), Clock, self._on_clock)

    def _on_clock(self, _message: Clock) -> None:
        self._received = time.monotonic()

    @property
    def time(self) -> float:
        """The latest simulated time [s] (NaN before the first clock message); up to 0.1 s
        old while the world is at rest (the executor's clock then goes out at 10 Hz)."""
        latest = self._sub.latest
        return math.nan if latest is None else latest.time

    def now(self, timeout: float = 5.0) -> float:
        """The simulated time now [s]: the latest message if it is fresh (:data:`CLOCK_FRESH`),
        else the next one (at most 0.1 s away at rest); raises DemoError if the clock is
        silent."""
        if time.monotonic() - self._received <= CLOCK_FRESH and not math.isnan(self.time):
            return self.time
        try:
            return self._sub.wait(timeout).time
        except BusTimeoutError:
            raise DemoError("no clock messages from the executor") from None

    def close(self) -> None:
        """Stop listening."""
        self._sub.close()


def block_error(sim: SimClient) -> tuple[float, float]:
    """Position [m] and yaw [rad] error of the toy block against the drop-off pose."""
    block = tf.from_pose(sim.get_model_state("toy_block"))
    goal = tf.from_pose(PLACE.pose)
    position = float(math.dist(block[:3, 3], goal[:3, 3]))
    angle = tf.rotation_error(block, goal)
    return position, min(angle, abs(math.pi - angle))


def running_robot(fleet: str) -> str:
    """The robot a fleet file drives."""
    return load_fleet(fleet).robot


def run_client(fleet: str, endpoint: str, report: DemoReport, echo: bool) -> None:
    """Run the example client (a real separate program) and collect its JSON step lines."""
    argv = [
        sys.executable,
        "-m",
        "examples.object_grabber_client",
        "--fleet",
        fleet,
        "--connect",
        endpoint,
        "--json",
    ]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    for line in proc.stdout:
        step = json.loads(line)
        report.steps.append(step)
        if echo:
            status = "ok" if step["return_code"] == 0 else f"FAILED: {step.get('message', '')}"
            print(f"  {step['step']}: {status}", flush=True)
    report.client_exit = proc.wait(timeout=600)


def demo_name(fleet: str) -> str:
    """The demo's own fleet name (``<fleet>-demo``): it never touches a fleet started by
    ``grabber up``, even on the same router."""
    return f"{load_fleet(fleet).name}-demo"


def run_demo(
    fleet: str,
    rate: str = "realtime",
    endpoint: str | None = None,
    echo: bool = True,
    record: Path | None = None,
) -> DemoReport:
    """Start ``fleet``, reset its world, run the example client, measure, stop the fleet.

    ``record``: a folder for snapshots of the key stages and a plot of the joints.
    """
    ep = endpoint or default_endpoints()[0]
    report = DemoReport(fleet)
    if echo:
        print(f"starting fleet {fleet} on {ep} (executor rate {rate}) ...", flush=True)
    with Fleet(
        fleet,
        name=demo_name(fleet),
        endpoint=ep,
        overrides={"executor.rate": rate},
        run_dir=run_root(),
        ready_timeout=120.0,
    ) as running:
        session = open_client([running.endpoint])
        clock = SimClock(session, running.name)
        try:
            sim = SimClient(session, running.name)
            sim.reset()
            if echo:
                print(f"fleet {running.name} ready; running the example client", flush=True)
            recorder = None
            if record is not None:
                recorder = RunRecorder(session, running.name, running_robot(fleet), record)
                recorder.snapshot("start")
            sim0, wall0 = clock.now(), time.monotonic()
            run_client(running.name, running.endpoint, report, echo)
            report.wall_time = time.monotonic() - wall0
            report.sim_time = clock.now() - sim0
            report.position_error, report.yaw_error = block_error(sim)
            if recorder is not None:
                recorder.snapshot("final")
                report.recording = recorder.finish()
        finally:
            clock.close()
            session.close()
    return report

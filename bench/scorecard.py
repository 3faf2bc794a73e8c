"""The goals of the performance and perception issues, each beside its figure from one
``make bench`` run: the last table ``bench/run_all.py`` prints, and a reader for a saved run.

    python bench/scorecard.py [out/bench.json]

Every figure is read from the figures a benchmark wrote (``run_all.py`` keeps them under the
benchmark's title); a benchmark that did not run, or failed, shows ``not measured``. The goals are
the issues' own (21: performance, 18: perception); each benchmark's own table gives the baseline
measured in the same run beside its figure.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
ROBOTS = ("ur10", "baxter")

#: The titles ``run_all.py`` files each benchmark's figures under.
BUS = "bus: service vs bare Zenoh, action overhead, fleet start-up"
MOTION = "motion planning"
SIM_SPEED = "simulation speed: the executor's loop vs a bare PyBullet loop"
EXECUTOR = "executor: query latency at --rate max, idle CPU"
CYCLE = "pick-and-place cycle, simulation speed, random poses"
PERCEPTION = "perception: depth camera and object_finder against ground truth"

#: The executor's loop over the bare loop, simulated s per CPU s, when this benchmark first
#: measured it (docs/performance.md, before the loop's first pass): the gap the issue asks to
#: close "most of" is 1 minus this.
SIM_CPU_RATIO_FIRST = {"ur10": 0.39, "baxter": 0.56}
#: "Most of the gap" [%]: more than half of it closed.
SIM_GAP_CLOSED_GOAL = 50.0

Reader = Callable[[dict[str, Any], str], float | None]


@dataclass(frozen=True)
class Goal:
    """One goal: how to read its figure for a robot from a run's results, and its bound."""

    issue: int
    figure: str
    unit: str
    read: Reader
    bound: dict[str, float]  # per robot; a robot without one is shown but not judged
    at_most: bool = True  # the figure must be ≤ bound (else ≥)
    #: What the goal column says of a figure with no bound at all (a baseline shown beside
    #: the goal above it).
    unbounded: str = ""

    def judge(self, value: float | None, robot: str) -> str:
        """``met``, ``NOT met``, ``-`` (no goal for this robot) or ``not measured``."""
        if value is None or math.isnan(value):
            return "not measured"
        if robot not in self.bound:
            return "-"
        bound = self.bound[robot]
        return "met" if (value <= bound if self.at_most else value >= bound) else "NOT met"

    def goal_text(self) -> str:
        if not self.bound:
            return self.unbounded
        sign = "≤" if self.at_most else "≥"
        unit = f" {self.unit}" if self.unit else ""
        bounds = set(self.bound.values())
        if bounds == {0.0} and self.at_most:
            return "none"
        if len(bounds) == 1 and len(self.bound) == len(ROBOTS):
            return f"{sign} {bounds.pop():g}{unit}"
        parts = [f"{robot} {sign} {bound:g}" for robot, bound in self.bound.items()]
        return ", ".join(parts) + unit


def figures(results: dict[str, Any], title: str) -> Any:
    """The figures a benchmark wrote, or None if it did not run or wrote none."""
    entry = results.get(title)
    return entry.get("figures") if isinstance(entry, dict) else None


def _by_robot(rows: Any, robot: str) -> dict[str, Any] | None:
    """The entry of a list of per-robot figures (``{"robot": …}``) for ``robot``."""
    if not isinstance(rows, list):
        return None
    return next((r for r in rows if isinstance(r, dict) and r.get("robot") == robot), None)


def _dig(value: Any, *path: str) -> float | None:
    for key in path:
        if not isinstance(value, dict) or key not in value:
            return None
        value = value[key]
    return float(value) if isinstance(value, int | float) else None


def start_up_s(results: dict[str, Any], robot: str) -> float | None:
    rows = figures(results, BUS)
    if not isinstance(rows, list):
        return None
    name = f"fleet {robot} start-up to ready [zygote]"
    row = next((r for r in rows if isinstance(r, dict) and r.get("figure") == name), None)
    ms = _dig(row, "median_ms")
    return None if ms is None else ms / 1e3


def precise_rate_worst_seed(results: dict[str, Any], robot: str) -> float | None:
    """The lowest share within 2 mm / 1° over the seeds run in sequence [%]."""
    cycle = figures(results, CYCLE)
    trials = cycle.get("random") if isinstance(cycle, dict) else None
    rates = [
        float(t["precise_rate"]) * 100
        for t in trials or []
        if isinstance(t, dict) and t.get("robot") == robot and "precise_rate" in t
    ]
    return min(rates) if rates else None


def sim_speed(key: str) -> Reader:
    return lambda results, robot: _dig(_by_robot(figures(results, SIM_SPEED), robot), key)


def gap_closed_percent(results: dict[str, Any], robot: str) -> float | None:
    """How much of the gap between the executor's loop and the bare loop (per CPU second) is
    closed since this benchmark first measured it [%]."""
    ratio = sim_speed("cpu_ratio")(results, robot)
    first = SIM_CPU_RATIO_FIRST[robot]
    return None if ratio is None else 100.0 * (ratio - first) / (1.0 - first)


def executor(*path: str) -> Reader:
    return lambda results, robot: _dig(_by_robot(figures(results, EXECUTOR), robot), *path)


def planning_margin_ms(results: dict[str, Any], robot: str) -> float | None:
    fleet = _dig(figures(results, MOTION), "through_fleet_ms", robot, "one request")
    alone = _dig(figures(results, MOTION), "through_fleet_ms", robot, "in process")
    return None if fleet is None or alone is None else fleet - alone


def perception(scene: str, *path: str, scale: float = 1.0) -> Reader:
    def read(results: dict[str, Any], robot: str) -> float | None:
        value = _dig(figures(results, PERCEPTION), robot, scene, *path)
        return None if value is None else value * scale

    return read


GOALS: tuple[Goal, ...] = (
    Goal(21, "fleet start-up to ready", "s", start_up_s, {"ur10": 1.5, "baxter": 2.5}),
    Goal(
        21,
        "within 2 mm / 1°, random pick-and-places in sequence (worst seed)",
        "%",
        precise_rate_worst_seed,
        {"ur10": 99.0, "baxter": 99.0},
        at_most=False,
    ),
    Goal(
        21,
        "simulation speed in process, × real time",
        "×",
        sim_speed("executor_x_real"),
        {"ur10": 40.0, "baxter": 20.0},
        at_most=False,
    ),
    Goal(
        21,
        "executor loop vs bare PyBullet loop per CPU s: the gap closed since 0.39 / 0.56",
        "%",
        gap_closed_percent,
        {"ur10": SIM_GAP_CLOSED_GOAL, "baxter": SIM_GAP_CLOSED_GOAL},
        at_most=False,
    ),
    Goal(
        21,
        "a grab's planning through the fleet − in process",
        "ms",
        planning_margin_ms,
        {"ur10": 5.0, "baxter": 5.0},
    ),
    Goal(
        21,
        "fleet at rest, all processes",
        "% of a core",
        executor("idle_cpu", "fleet_total_percent"),
        {"ur10": 3.0},
    ),
    Goal(
        21,
        "sim/get_model_state p99 during motion at --rate max",
        "ms",
        executor("query", "moving", "p99_ms"),
        {"ur10": 5.0, "baxter": 5.0},
    ),
    Goal(
        21,
        "  the same to a service that does nothing, alternating with it: the floor",
        "ms",
        executor("query", "floor", "moving", "p99_ms"),
        {},
        unbounded="(baseline, same run)",
    ),
    *(
        goal
        for scene, label, position_mm, yaw_deg in (
            ("single", "single block", 2.0, 1.0),
            ("touching", "touching objects", 5.0, 3.0),
        )
        for goal in (
            Goal(
                18,
                f"{label} found",
                "%",
                perception(scene, "found_rate", scale=100),
                {"ur10": 99.0, "baxter": 99.0},
                at_most=False,
            ),
            Goal(
                18,
                f"{label} position p95",
                "mm",
                perception(scene, "position_m", "p95", scale=1e3),
                {"ur10": position_mm, "baxter": position_mm},
            ),
            Goal(
                18,
                f"{label} yaw p95",
                "°",
                perception(scene, "yaw_deg", "p95"),
                {"ur10": yaw_deg, "baxter": yaw_deg},
            ),
        )
    ),
    *(
        Goal(
            18,
            f"false positives, {scene} scenes",
            "",
            perception(scene, "false_positives"),
            {"ur10": 0.0, "baxter": 0.0},
        )
        for scene in ("single", "clutter", "touching")
    ),
    *(
        Goal(
            18,
            f"object_finder request p95, {scene}",
            "ms",
            perception(scene, "request_s", "p95", scale=1e3),
            {"ur10": 150.0, "baxter": 150.0},
        )
        for scene in ("single", "clutter", "touching")
    ),
)


def rows(results: dict[str, Any]) -> Iterator[tuple[str, ...]]:
    """One row per goal: issue, figure, each robot's value and verdict, the goal."""
    for goal in GOALS:
        cells = []
        for robot in ROBOTS:
            value = goal.read(results, robot)
            verdict = goal.judge(value, robot)
            shown = "" if value is None or math.isnan(value) else f"{value:.3g} "
            cells.append(f"{shown}{verdict}".strip())
        yield (f"#{goal.issue}", goal.figure, *cells, goal.goal_text())


def print_scorecard(results: dict[str, Any]) -> int:
    """Print the table; return how many judged figures missed their goal."""
    table = list(rows(results))
    header = ("issue", "figure", *ROBOTS, "goal")
    widths = [max(len(r[i]) for r in [header, *table]) for i in range(len(header))]
    print("\n=== goals of the open issues " + "=" * 42)
    for row in [header, *table]:
        print("  ".join(cell.ljust(width) for cell, width in zip(row, widths, strict=True)))
    missed = sum(cell.endswith("NOT met") for row in table for cell in row[2 : 2 + len(ROBOTS)])
    unmeasured = sum(cell == "not measured" for row in table for cell in row[2 : 2 + len(ROBOTS)])
    print(f"{missed} figure(s) not met, {unmeasured} not measured in this run")
    return missed


def main() -> int:
    path = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "out" / "bench.json"
    print_scorecard(json.loads(path.read_text()))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Joint-space paths around obstacles: OMPL's RRTConnect, then path simplification.

A joint move whose direct, time-optimal profile collides for every goal configuration is planned
here: RRTConnect searches the arm's joint space from the start to any of the goal configurations
(several IK solutions are one goal region), with a configuration test (the collision checker
with the plan's intended contacts) as OMPL's state validity checker; OMPL's path simplifier then
shortens the path (vertex reduction and rope shortcutting, one pass each). The result is a
polyline of joint waypoints, which the planner times passing its corners (one ruckig profile per
segment; measured: one profile of a path parameter along a smoothed polyline took 2–5 times
longer than the segments, since the tightest corner limits the whole path).

OMPL's objects live only inside :func:`find_detour` (its nanobind layer reports objects still
alive at interpreter exit as leaks).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from services.cart_move.errors import NoPathError, PlanningTimeoutError

FloatArray = NDArray[np.float64]
#: A configuration test: True when the arm may be at these joints [rad].
Validity = Callable[[FloatArray], bool]

#: The name results give the planner by.
PLANNER_NAME = "RRTConnect"
#: How far the search may leave the box spanned by start and goals, per joint [rad].
SEARCH_MARGIN = np.pi
#: Largest joint-space step (Euclidean) between two configurations OMPL checks [rad] (a link 1 m
#: from a joint moves 2 cm: the search's margin covers that); the timed trajectory is checked
#: again at the planner's collision resolution.
SEARCH_RESOLUTION = 0.02

ou.setLogLevel(ou.LogLevel.LOG_WARN)


@dataclass(frozen=True)
class Detour:
    """A collision-free joint polyline ``waypoints`` (n×dof [rad]) from the start to a goal,
    ``goal_index`` into the goals given, and the time its search and simplification took [s]."""

    waypoints: FloatArray
    goal_index: int
    search_time: float
    simplify_time: float
    planner: str = PLANNER_NAME

    @property
    def planning_time(self) -> float:
        """Search and simplification [s]."""
        return self.search_time + self.simplify_time


def find_detour(
    valid: Validity,
    q_start: FloatArray,
    goals: Sequence[FloatArray],
    lower: FloatArray,
    upper: FloatArray,
    budget: float,
) -> Detour:
    """A collision-free joint path from ``q_start`` to one of ``goals`` within the joint limits
    ``lower`` / ``upper`` [rad], found within ``budget`` [s] (search and simplification).

    Raises :class:`NoPathError` when the start or every goal is itself in collision, and
    :class:`PlanningTimeoutError` when no path is found within the budget.
    """
    started = time.perf_counter()
    if not budget > 0.0:
        raise PlanningTimeoutError(f"no planning time left (budget {budget:.3f} s)", budget)
    q0 = np.asarray(q_start, dtype=float)
    if not valid(q0):
        raise NoPathError("the start configuration is in collision: no path can leave it")
    free = [(i, np.asarray(g, dtype=float)) for i, g in enumerate(goals) if valid(g)]
    if not free:
        raise NoPathError(
            f"every goal configuration ({len(goals)}) is in collision: the goal is blocked"
        )
    span = np.vstack([q0, *(g for _, g in free)])
    low = np.maximum(lower, span.min(axis=0) - SEARCH_MARGIN)
    high = np.minimum(upper, span.max(axis=0) + SEARCH_MARGIN)
    candidates = [g for _, g in free]
    waypoints, goal_q, search, simplify = _search(valid, q0, candidates, low, high, budget)
    index = next(i for i, g in free if g is goal_q)
    spent = time.perf_counter() - started
    if waypoints is None:
        raise PlanningTimeoutError(
            f"{PLANNER_NAME} found no collision-free joint path to {len(free)} goal "
            f"configuration(s) within {budget:.2f} s (searched {spent:.2f} s): the goal may "
            "be enclosed by obstacles",
            budget,
        )
    return Detour(waypoints, index, search, simplify)


def _search(
    valid: Validity,
    q0: FloatArray,
    goals: list[FloatArray],
    low: FloatArray,
    high: FloatArray,
    budget: float,
) -> tuple[FloatArray | None, FloatArray, float, float]:
    """One OMPL problem: the simplified polyline (None: not found in time), the goal reached and
    the search and simplification times [s]."""
    dof = q0.size
    space = ob.RealVectorStateSpace(dof)
    bounds = ob.RealVectorBounds(dof)
    for i in range(dof):
        bounds.setLow(i, float(low[i]))
        bounds.setHigh(i, float(high[i]))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    buffer = np.empty(dof)

    def check(state: ob.State) -> bool:
        for i in range(dof):
            buffer[i] = state[i]
        return valid(buffer)

    setup.setStateValidityChecker(check)
    info = setup.getSpaceInformation()
    info.setStateValidityCheckingResolution(SEARCH_RESOLUTION / space.getMaximumExtent())
    start = info.allocState()
    for i in range(dof):
        start[i] = float(q0[i])
    setup.setStartState(start)
    region = ob.GoalStates(info)
    for goal in goals:
        state = info.allocState()
        for i in range(dof):
            state[i] = float(goal[i])
        region.addState(state)
    setup.setGoal(region)
    setup.setPlanner(og.RRTConnect(info))
    t0 = time.perf_counter()
    status = setup.solve(budget)
    search = time.perf_counter() - t0
    if status.getStatus() != ob.PlannerStatus.EXACT_SOLUTION:
        return None, goals[0], search, 0.0
    t1 = time.perf_counter()
    path = setup.getSolutionPath()
    # One pass each (measured: OMPL's full simplifySolution took 10–30 times longer for paths
    # 10–20 % shorter in time on the UR10 and longer on Baxter).
    simplifier = og.PathSimplifier(info)
    simplifier.reduceVertices(path)
    simplifier.ropeShortcutPath(path)
    simplifier.reduceVertices(path)
    simplify = time.perf_counter() - t1
    waypoints = np.array(
        [[path.getState(k)[i] for i in range(dof)] for k in range(path.getStateCount())]
    )
    end = waypoints[-1]
    reached = min(goals, key=lambda g: float(np.max(np.abs(g - end))))
    waypoints[-1] = reached  # exactly the goal configuration
    return waypoints, reached, search, simplify

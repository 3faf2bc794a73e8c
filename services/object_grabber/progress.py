"""The feedback of every object_grabber task: its stages and their ``progress`` (0–1), in one table.

A stage with a span is a motion: while the arm moves its progress runs from ``start`` to
``start + span`` with the motion's own progress. docs/interfaces.md lists the stages a client sees.
"""

from __future__ import annotations

from dataclasses import dataclass

from schemas.codes import ActionCode


@dataclass(frozen=True)
class Stage:
    """One feedback stage: its name, its progress when it begins and the span a motion covers."""

    name: str
    start: float
    span: float = 0.0

    def at(self, fraction: float) -> float:
        """The progress ``fraction`` (0–1) of the way through this stage's motion."""
        return round(self.start + self.span * min(max(fraction, 0.0), 1.0), 4)


def _stages(*stages: Stage) -> dict[str, Stage]:
    return {s.name: s for s in stages}


#: Every task's stages in the order a client sees them.
STAGES: dict[ActionCode, dict[str, Stage]] = {
    ActionCode.GRAB_OBJECT: _stages(
        Stage("plan", 0.0),
        Stage("open", 0.05),
        Stage("approach", 0.1, 0.4),
        Stage("descend", 0.5, 0.15),
        Stage("grasp", 0.65),
        Stage("verify", 0.7),
        Stage("back off", 0.75, 0.25),  # nothing held after GRASP: released, backing off
        Stage("depart", 0.75, 0.25),
        Stage("done", 1.0),
    ),
    ActionCode.DROPOFF_OBJECT: _stages(
        Stage("verify", 0.0),
        Stage("plan", 0.02),
        Stage("approach", 0.05, 0.45),
        Stage("place", 0.5, 0.15),
        Stage("release", 0.65),
        Stage("depart", 0.7, 0.3),
        Stage("done", 1.0),
    ),
    ActionCode.STRADDLE_OBJECT: _stages(
        Stage("plan", 0.0),
        Stage("open", 0.05),
        Stage("approach", 0.1, 0.6),
        Stage("descend", 0.7, 0.3),
    ),
    ActionCode.MOVE_TO_WAITING_POSE: _stages(
        Stage("plan", 0.0),
        Stage("back_off", 0.05, 0.15),  # refused from a contact: backing off first
        Stage("waiting_pose", 0.05, 0.95),
    ),
    ActionCode.CART_MOVE_CURRENT_TO_CART_GOAL: _stages(
        Stage("plan", 0.0),
        Stage("move", 0.05, 0.95),
    ),
}

#: The waiting pose's motion after a back-off: its progress follows the back-off's.
WAITING_POSE_AFTER_BACK_OFF = Stage("waiting_pose", 0.2, 0.8)

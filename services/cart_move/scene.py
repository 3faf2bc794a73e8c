"""The live scene a plan is checked against: obstacles from the simulator, the held object and
the intended contacts (docs/interfaces.md, cart_move).

* Obstacles are every model in the simulator but the robot, spawned ones included, by part at
  their live poses (``sim/list_models`` details, asked for every planning request: the motions
  of one request share it), and the world file's floor. What the gripper holds moves with the
  tool instead.
* The held object comes from the gripper hardware (the vacuum names it; stalled fingers hold the
  movable model nearest the tool).
* Straight lines may touch near their start or end: with a goal's ``object_pose``, the gripper
  the model at that pose and the held object what it rests on there (:mod:`.targets`); without
  it, the gripper any movable model and the held object any static one. Joint moves may touch
  the same near their start only (moving away from an object a stopped task left the gripper
  touching or holding on the table); nothing after that.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import numpy as np

from objectgrabber import transforms as tf
from objectgrabber.sdk.sim import HardwareClient, SimClient
from robots.world_file import WorldSpec, load_world
from schemas.sim import HardwareState, ModelPart
from services.cart_move.collision import ATTACHED, GRIPPER, AllowedContacts, pair
from services.cart_move.planner import CollisionQuery
from services.cart_move.targets import supports, target_model
from services.cart_move.world import AttachedObject, Obstacle, Shape, ground_slab, model_of

#: Farthest a stalled gripper's held object may be from the tool [m].
HOLD_RADIUS = 0.06
#: How near the start or end of a line the intended contacts are allowed [m of tool travel].
CONTACT_ZONE = 0.012


@dataclass(frozen=True)
class SceneState:
    """What the scene was at one moment: every model's parts (live poses, world), each model's
    mass [kg] and the held model's name."""

    parts: list[Obstacle]
    masses: dict[str, float]
    held: str

    @property
    def movable(self) -> set[str]:
        """Models with mass."""
        return {name for name, mass in self.masses.items() if mass > 0.0}

    @property
    def static(self) -> set[str]:
        """Models without mass."""
        return {name for name, mass in self.masses.items() if mass == 0.0}


class Scene:
    """Builds obstacles and collision queries from the simulator and the gripper hardware."""

    def __init__(self, world: str, sim: SimClient, hw: HardwareClient, robot: str) -> None:
        self.spec: WorldSpec = load_world(world)
        self._sim = sim
        self._hw = hw
        self._robot = robot
        #: The last answer's parts as they came and as obstacles: a scene that did not change
        #: since (equal parts, compared field by field) is not converted again.
        self._last: tuple[list[ModelPart], list[Obstacle], dict[str, float]] = ([], [], {})

    def state(self, tool: np.ndarray) -> SceneState:
        """Every model's parts and what the gripper holds (tool pose 4×4); asked at once."""
        return self.ask()(tool)

    def ask(self) -> Callable[[np.ndarray], SceneState]:
        """Send the scene's queries now, before the tool pose is known; the returned function
        waits for their answers and makes the :meth:`state` at that tool pose (4×4)."""
        hardware = self._hw.request_state()
        parts = self._sim.request_model_parts()

        def state(tool: np.ndarray) -> SceneState:
            raw = parts()
            last_raw, found, masses = self._last
            if raw != last_raw:
                found = [_obstacle(part) for part in raw]
                masses = {model_of(part.model_name): part.mass for part in raw}
                self._last = (raw, found, masses)
            held = self._held(found, masses, tool, hardware.result())
            return SceneState(list(found), dict(masses), held)

        return state

    def _held(
        self,
        parts: list[Obstacle],
        masses: dict[str, float],
        tool: np.ndarray,
        state: HardwareState,
    ) -> str:
        if state.vacuum is not None:
            return state.vacuum.holding
        fingers = state.fingers
        if fingers is None or not fingers.stalled:
            return ""
        near = [
            (float(np.linalg.norm(part.pose[:3, 3] - tool[:3, 3])), model_of(part.name))
            for part in parts
            if masses.get(model_of(part.name), 0.0) > 0.0
        ]
        near = [n for n in near if n[0] < HOLD_RADIUS]
        return min(near)[1] if near else ""

    def obstacles(self, state: SceneState) -> list[Obstacle]:
        """Every obstacle but the held object."""
        out = [p for p in state.parts if model_of(p.name) != state.held]
        if self.spec.physics.ground:
            out.append(ground_slab())
        return out

    def attached(self, state: SceneState, tool: np.ndarray) -> AttachedObject | None:
        """The held object as a body fixed to the tool (its first part's shape)."""
        if not state.held:
            return None
        part = next((p for p in state.parts if model_of(p.name) == state.held), None)
        if part is None:
            return None
        return AttachedObject(state.held, part.shape, part.size, tf.inverse(tool) @ part.pose)

    def query(
        self,
        state: SceneState,
        tool: np.ndarray,
        line: bool,
        object_pose: np.ndarray | None = None,
    ) -> CollisionQuery:
        """The collision query of one plan (``line``: a straight-line move; ``object_pose``:
        the pose of the object grasped or placed, 4×4 world, when the caller names it)."""
        attached = self.attached(state, tool)
        # the held object sits in the gripper (fingers squeeze it by a millimetre)
        always = frozenset([pair(GRIPPER, ATTACHED)] if attached is not None else [])
        if object_pose is None:
            ends = frozenset(
                [pair(GRIPPER, m) for m in state.movable if m != state.held]
                + [pair(ATTACHED, s) for s in state.static]
            )
        elif attached is not None:
            ends = frozenset(
                pair(ATTACHED, m) for m in supports(state.parts, object_pose, state.held)
            )
        else:
            target = target_model(state.parts, state.movable, object_pose)
            ends = frozenset([pair(GRIPPER, target)] if target else [])
        if not line:  # moving away from what a stopped task left it touching
            return CollisionQuery(
                attached, AllowedContacts(always, ends, frozenset(), CONTACT_ZONE)
            )
        return CollisionQuery(attached, AllowedContacts(always, ends, ends, CONTACT_ZONE))


def _obstacle(part: ModelPart) -> Obstacle:
    shape = cast(Shape, part.shape)  # checked by Obstacle
    return Obstacle(part.model_name, shape, tuple(part.size), tf.from_pose(part.pose))

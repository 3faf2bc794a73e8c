"""The live scene a plan is checked against: obstacles from the simulator, the held object and
the intended contacts (docs/robots.md, "Collision checks").

* Obstacles are the world file's models at their live poses (``sim/get_model_state``) and the
  floor. Models spawned at run time are not known by shape here and are not checked.
* The held object comes from the gripper hardware (the vacuum names it; stalled fingers hold the
  movable model nearest the tool) and moves with the tool.
* Straight lines may touch: the gripper with a movable model near their start or end (the
  target object from approach to grasp and from place to depart), and the held object with the
  table near their start or end (lifting it off, putting it down). Joint moves may touch the
  same near their start only (moving away from an object a stopped task left the gripper
  touching or holding on the table); nothing after that.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from objectgrabber import transforms as tf
from objectgrabber.sdk.sim import HardwareClient, SimClient
from robots.world_file import WorldSpec, load_world
from schemas.sim import HardwareState
from services.cart_move.collision import ATTACHED, GRIPPER, AllowedContacts, pair
from services.cart_move.planner import CollisionQuery
from services.cart_move.world import AttachedObject, obstacles_from_world

#: Farthest a stalled gripper's held object may be from the tool [m].
HOLD_RADIUS = 0.06
#: How near the start or end of a line the intended contacts are allowed [m of tool travel].
CONTACT_ZONE = 0.012


@dataclass(frozen=True)
class SceneState:
    """What the scene was at one moment: live poses [4×4 world] and the held model's name."""

    poses: dict[str, np.ndarray]
    held: str


class Scene:
    """Builds obstacles and collision queries from the simulator and the gripper hardware."""

    def __init__(self, world: str, sim: SimClient, hw: HardwareClient, robot: str) -> None:
        self.spec: WorldSpec = load_world(world)
        self._sim = sim
        self._hw = hw
        self._robot = robot
        self.movable = [m.name for m in self.spec.models if m.mass > 0]
        self.static = [m.name for m in self.spec.models if m.mass == 0]

    def state(self, tool: np.ndarray) -> SceneState:
        """Live poses of the world file's models and what the gripper holds (tool pose 4×4);
        all asked at once. A model deleted from the simulation is left out (its file pose is
        used for collisions)."""
        return self.request_state(tool)()

    def request_state(self, tool: np.ndarray) -> Callable[[], SceneState]:
        """Ask for :meth:`state` now and return at once; the returned function waits for the
        answers (a plan computes its path meanwhile)."""
        hardware = self._hw.request_state()
        live = self._sim.request_model_states([model.name for model in self.spec.models])

        def state() -> SceneState:
            poses = {name: tf.from_pose(pose) for name, pose in live().items()}
            return SceneState(poses, self._held(poses, tool, hardware.result()))

        return state

    def _held(self, poses: dict[str, np.ndarray], tool: np.ndarray, state: HardwareState) -> str:
        if state.vacuum is not None:
            return state.vacuum.holding
        fingers = state.fingers
        if fingers is None or not fingers.stalled:
            return ""
        near = [
            (float(np.linalg.norm(poses[m][:3, 3] - tool[:3, 3])), m)
            for m in self.movable
            if m in poses
        ]
        near = [n for n in near if n[0] < HOLD_RADIUS]
        return min(near)[1] if near else ""

    def obstacles(self, state: SceneState) -> list:
        """Every obstacle but the held object."""
        exclude = (state.held,) if state.held else ()
        return obstacles_from_world(self.spec, state.poses, exclude)

    def attached(self, state: SceneState, tool: np.ndarray) -> AttachedObject | None:
        """The held object as a body fixed to the tool (shape from the world file)."""
        if not state.held or state.held not in state.poses:
            return None
        model = next(m for m in self.spec.models if m.name == state.held)
        shape = model.shapes[0]
        return AttachedObject(
            state.held, shape.shape, tuple(shape.size), tf.inverse(tool) @ state.poses[state.held]
        )

    def query(self, state: SceneState, tool: np.ndarray, line: bool) -> CollisionQuery:
        """The collision query of one plan (``line``: a straight-line move)."""
        attached = self.attached(state, tool)
        # the held object sits in the gripper (fingers squeeze it by a millimetre)
        always = frozenset([pair(GRIPPER, ATTACHED)] if attached is not None else [])
        ends = frozenset(
            [pair(GRIPPER, m) for m in self.movable if m != state.held]
            + [pair(ATTACHED, s) for s in self.static]
        )
        if not line:
            return CollisionQuery(
                attached, AllowedContacts(always, ends, frozenset(), CONTACT_ZONE)
            )
        return CollisionQuery(attached, AllowedContacts(always, ends, ends, CONTACT_ZONE))

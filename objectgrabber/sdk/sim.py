"""Typed clients of the executor's simulator (``sim/*``) and gripper hardware (``hw/*``)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import zenoh

from objectgrabber.bus.errors import ServiceError
from objectgrabber.bus.service import PendingReply, ServiceClient
from schemas import keys
from schemas.codes import ErrorCode
from schemas.geometry import Pose
from schemas.sim import (
    Empty,
    FingersCommand,
    FingersState,
    HardwareState,
    ListModels,
    ModelList,
    ModelName,
    ModelPart,
    ModelState,
    Ok,
    Snapshot,
    SnapshotReply,
    SpawnModel,
    VacuumCommand,
    VacuumState,
)


class SimClient:
    """The simulated world of one fleet: model poses (in ``world``), spawning, reset, pictures."""

    def __init__(self, session: zenoh.Session, fleet: str, timeout: float = 10.0) -> None:
        self._session = session
        self._fleet = fleet
        self._timeout = timeout

    def _client(self, op: str, reply_type: type) -> ServiceClient[Any]:
        return ServiceClient(
            self._session, keys.sim_key(self._fleet, op), reply_type, timeout=self._timeout
        )

    def get_model_state(self, model_name: str) -> Pose:
        """The pose of a model in ``world``."""
        reply: ModelState = self._client(keys.GET_MODEL_STATE, ModelState).call(
            ModelName(model_name)
        )
        return reply.pose

    def get_model_states(self, model_names: Sequence[str]) -> dict[str, Pose]:
        """The poses of several models in ``world``, asked all at once; a model the simulator
        does not have is left out."""
        return self.request_model_states(model_names)()

    def request_model_states(self, model_names: Sequence[str]) -> Callable[[], dict[str, Pose]]:
        """Ask for :meth:`get_model_states` now and return at once; the returned function
        waits for the answers."""
        client = self._client(keys.GET_MODEL_STATE, ModelState)
        pending = [(name, client.request(ModelName(name))) for name in model_names]

        def poses() -> dict[str, Pose]:
            found: dict[str, Pose] = {}
            for name, reply in pending:
                try:
                    found[name] = reply.result().pose
                except ServiceError as exc:
                    if exc.code != ErrorCode.UNKNOWN_MODEL:
                        raise
            return found

        return poses

    def set_model_state(self, model_name: str, pose: Pose) -> None:
        """Move a model to ``pose`` in ``world`` (at rest)."""
        self._client(keys.SET_MODEL_STATE, Ok).call(ModelState(model_name, pose))

    def list_models(self) -> list[str]:
        """The names of the models in the world."""
        reply: ModelList = self._client(keys.LIST_MODELS, ModelList).call(ListModels())
        return reply.models

    def model_parts(self) -> list[ModelPart]:
        """The shapes of every model but the robot at their live poses (``list_models``
        details): boxes and cylinders, a composite model's by part (``table/top``)."""
        return self.request_model_parts()()

    def request_model_parts(self) -> Callable[[], list[ModelPart]]:
        """Ask for :meth:`model_parts` now and return at once; the returned function waits."""
        pending = self._client(keys.LIST_MODELS, ModelList).request(ListModels(details=True))
        return lambda: list(pending.result().details)

    def spawn_model(self, request: SpawnModel) -> None:
        """Add a box or cylinder to the world."""
        self._client(keys.SPAWN_MODEL, Ok).call(request)

    def delete_model(self, model_name: str) -> None:
        """Remove a model from the world."""
        self._client(keys.DELETE_MODEL, Ok).call(ModelName(model_name))

    def reset(self) -> None:
        """Every model back to its first pose, the arm at its waiting pose, the gripper open."""
        self._client(keys.RESET, Ok).call(Empty())

    def snapshot(self, request: Snapshot | None = None) -> bytes:
        """A PNG picture of the scene."""
        reply: SnapshotReply = self._client(keys.SNAPSHOT, SnapshotReply).call(
            request or Snapshot()
        )
        return reply.png


class HardwareClient:
    """The gripper hardware as the arm's driver exposes it (vacuum and fingers)."""

    def __init__(self, session: zenoh.Session, fleet: str, timeout: float = 5.0) -> None:
        self._vacuum = ServiceClient[VacuumState](
            session, keys.hw_key(fleet, keys.VACUUM), VacuumState, timeout=timeout
        )
        self._fingers = ServiceClient[FingersState](
            session, keys.hw_key(fleet, keys.FINGERS), FingersState, timeout=timeout
        )
        self._state = ServiceClient[HardwareState](
            session, keys.hw_key(fleet, keys.HW_STATE), HardwareState, timeout=timeout
        )

    def vacuum(self, enable: bool) -> VacuumState:
        """Switch the vacuum on or off; the reply says what it holds."""
        return self._vacuum.call(VacuumCommand(enable))

    def fingers(self, position: float, max_effort: float) -> FingersState:
        """Command the finger gap [m] with a force cap [N]; returns at once (``moving``)."""
        return self._fingers.call(FingersCommand(position, max_effort))

    def state(self) -> HardwareState:
        """What the gripper hardware is doing and holding now."""
        return self._state.call(None)

    def request_state(self) -> PendingReply[HardwareState]:
        """Ask for :meth:`state` now and return at once (``.result()`` waits for it)."""
        return self._state.request(None)

"""Typed client of the generic gripper service."""

from __future__ import annotations

import zenoh

from objectgrabber.bus.service import ServiceClient
from schemas import keys
from schemas.codes import GripperCommand
from schemas.gripper import GripperReply, GripperRequest


class GripperClient:
    """GRASP / RELEASE / TEST_GRASP on whatever gripper the fleet has fitted."""

    def __init__(self, session: zenoh.Session, fleet: str, timeout: float = 10.0) -> None:
        self._client = ServiceClient[GripperReply](
            session, keys.service_key(fleet, keys.GRIPPER), GripperReply, timeout=timeout
        )

    def command(self, code: GripperCommand, upper: float = 0.0, lower: float = 0.0) -> GripperReply:
        """Send one command; ``success`` is the truth read back from the hardware."""
        return self._client.call(GripperRequest(int(code), upper, lower))

    def grasp(self) -> GripperReply:
        """Close / switch on; success only if something is held afterwards."""
        return self.command(GripperCommand.GRASP)

    def release(self) -> GripperReply:
        """Open / switch off; success only if nothing is held afterwards."""
        return self.command(GripperCommand.RELEASE)

    def holding(self) -> bool:
        """Whether something is held now (TEST_GRASP)."""
        return self.command(GripperCommand.TEST_GRASP).holding

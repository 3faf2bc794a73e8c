"""Gripper drivers: the generic GRASP / RELEASE / TEST_GRASP mapped onto one kind of hardware.

Every answer is the truth read back from the hardware: GRASP succeeds only if something is held
afterwards, RELEASE only if nothing is. Waits are bounded by the hardware's own state (the
fingers stop moving), never fixed sleeps.
"""

from __future__ import annotations

import time
from typing import Protocol

from objectgrabber.sdk.sim import HardwareClient
from robots.catalogue import GripperSpec, ParallelJawGripper, PassiveTool, VacuumGripper
from robots.spec import FingersHardware, GripperHardware, VacuumHardware
from schemas.gripper import GripperReply


class GripperDriverError(Exception):
    """The fitted gripper does not match the robot's gripper hardware."""


class GripperDriver(Protocol):
    """What every driver answers."""

    def grasp(self, gap: float | None = None, effort: float | None = None) -> GripperReply: ...
    def release(self) -> GripperReply: ...
    def test_grasp(self) -> GripperReply: ...


class VacuumDriver:
    """A vacuum cup: GRASP switches it on, RELEASE off; it holds what the hardware attached."""

    def __init__(self, hw: HardwareClient) -> None:
        self._hw = hw

    def grasp(self, gap: float | None = None, effort: float | None = None) -> GripperReply:
        """Vacuum on; if nothing attaches, switch it off again and say so."""
        state = self._hw.vacuum(True)
        if state.holding:
            return GripperReply(True, True, f"vacuum on, holding {state.holding}")
        self._hw.vacuum(False)
        return GripperReply(False, False, "nothing at the cup face: vacuum switched off again")

    def release(self) -> GripperReply:
        """Vacuum off; success if nothing is held afterwards."""
        state = self._hw.vacuum(False)
        if state.holding:
            return GripperReply(False, True, f"vacuum off but still holding {state.holding}")
        return GripperReply(True, False, "vacuum off, nothing held")

    def test_grasp(self) -> GripperReply:
        """Whether the cup holds something."""
        vac = self._hw.state().vacuum
        holding = bool(vac and vac.holding)
        msg = f"holding {vac.holding}" if vac and vac.holding else "nothing held"
        return GripperReply(holding, holding, msg)


class FingersDriver:
    """Parallel jaws: RELEASE opens fully; GRASP closes with a force cap until the fingers stall.

    An object is held when the fingers stalled with a gap above the fully closed one
    (``min_opening`` + ``HOLD_MARGIN``).
    """

    HOLD_MARGIN = 0.002  # [m]

    def __init__(
        self,
        hw: HardwareClient,
        spec: ParallelJawGripper,
        hardware: FingersHardware,
        timeout: float = 5.0,
    ) -> None:
        self._hw = hw
        self._spec = spec
        self._hardware = hardware
        self._timeout = timeout

    def _settle(self) -> tuple[float, bool]:
        """Wait until the fingers stop; return (gap [m], stalled)."""
        deadline = time.monotonic() + self._timeout
        while True:
            fingers = self._hw.state().fingers
            if fingers is None:
                raise GripperDriverError("the hardware reports no fingers")
            if not fingers.moving:
                return fingers.position, fingers.stalled
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"fingers still moving after {self._timeout} s (gap {fingers.position:.4f} m)"
                )
            time.sleep(0.005)

    def _holding(self, gap: float, stalled: bool) -> bool:
        return stalled and gap > self._spec.min_opening + self.HOLD_MARGIN

    def grasp(self, gap: float | None = None, effort: float | None = None) -> GripperReply:
        """Close (to ``gap`` [m], default fully) with ``effort`` [N] (default the hardware's)."""
        target = self._spec.min_opening if gap is None else gap
        force = self._hardware.max_effort if effort is None else effort
        self._hw.fingers(target, force)
        try:
            position, stalled = self._settle()
        except TimeoutError as exc:
            return GripperReply(False, False, str(exc))
        if self._holding(position, stalled):
            return GripperReply(True, True, f"fingers stalled at {position * 1000:.1f} mm: held")
        return GripperReply(
            False, False, f"fingers closed to {position * 1000:.1f} mm without meeting an object"
        )

    #: Open commands a RELEASE sends before it reports the fingers stuck (pads squeezed into a
    #: box can cling for a moment, which the hardware reports as a stall).
    RELEASE_ATTEMPTS = 3

    def release(self) -> GripperReply:
        """Open fully; success if nothing is held afterwards."""
        position, stalled = 0.0, True
        for _ in range(self.RELEASE_ATTEMPTS):
            self._hw.fingers(self._spec.max_opening, self._hardware.max_effort)
            try:
                position, stalled = self._settle()
            except TimeoutError as exc:
                return GripperReply(False, True, str(exc))
            if not stalled:
                return GripperReply(True, False, f"fingers open at {position * 1000:.1f} mm")
        return GripperReply(
            False,
            True,
            f"fingers stalled opening at {position * 1000:.1f} mm "
            f"({self.RELEASE_ATTEMPTS} attempts)",
        )

    def test_grasp(self) -> GripperReply:
        """Whether the fingers are stalled on something."""
        fingers = self._hw.state().fingers
        if fingers is None:
            return GripperReply(False, False, "the hardware reports no fingers")
        holding = self._holding(fingers.position, fingers.stalled)
        gap = f"{fingers.position * 1000:.1f} mm"
        return GripperReply(holding, holding, f"holding at {gap}" if holding else f"empty ({gap})")


class PassiveDriver:
    """A passive tool: nothing to actuate, nothing it can hold, no sensor."""

    def grasp(self, gap: float | None = None, effort: float | None = None) -> GripperReply:
        """A passive tool cannot grasp."""
        return GripperReply(False, False, "a passive tool cannot grasp")

    def release(self) -> GripperReply:
        """Nothing to let go of: a passive tool never holds anything."""
        return GripperReply(True, False, "a passive tool holds nothing")

    def test_grasp(self) -> GripperReply:
        """A passive tool has no sensor; it can never hold anything, so it reports not holding."""
        return GripperReply(False, False, "a passive tool has no grasp sensor and holds nothing")


def make_driver(spec: GripperSpec, hardware: GripperHardware, hw: HardwareClient) -> GripperDriver:
    """The driver for a catalogue gripper fitted on a robot with ``hardware``."""
    if isinstance(spec, PassiveTool):
        return PassiveDriver()
    if isinstance(spec, VacuumGripper):
        if not isinstance(hardware, VacuumHardware):
            raise GripperDriverError(
                f"gripper {spec.id} {spec.name} is a vacuum but the robot's gripper hardware is "
                f"{type(hardware).__name__}"
            )
        return VacuumDriver(hw)
    if isinstance(spec, ParallelJawGripper):
        if not isinstance(hardware, FingersHardware):
            raise GripperDriverError(
                f"gripper {spec.id} {spec.name} has parallel jaws but the robot's gripper "
                f"hardware is {type(hardware).__name__}"
            )
        return FingersDriver(hw, spec, hardware)
    raise GripperDriverError(f"no driver for gripper kind {type(spec).__name__}")

"""The executor's exceptions: one root, :class:`ExecutorError`, with one subclass per failure."""

from __future__ import annotations

from schemas.codes import TrajectoryError


class ExecutorError(Exception):
    """Root of every error the executor raises."""


class UnknownModelError(ExecutorError, KeyError):
    """A model name that is not in the world; the message lists the known models."""

    def __init__(self, name: str, known: list[str]) -> None:
        self.name = name
        self.known = list(known)
        super().__init__(
            f"unknown model {name!r}; known models: {', '.join(self.known) or '(none)'}"
        )

    def __str__(self) -> str:  # KeyError would otherwise print the message with quotes
        return str(self.args[0])


class ModelExistsError(ExecutorError):
    """``spawn_model`` with a name that is already taken."""


class ProtectedModelError(ExecutorError):
    """An operation the robot model does not allow (moving or deleting the robot)."""


class InvalidModelError(ExecutorError):
    """A model description with a bad shape, size, mass or colour."""


class ModelOverlapError(InvalidModelError):
    """``spawn_model`` where the new model would sink into another body."""


class InvalidSnapshotError(ExecutorError, ValueError):
    """A snapshot request with a bad camera (eye / target not 3 values, or equal)."""


class NoCameraError(ExecutorError):
    """A camera request to a world whose file has no ``[camera]``."""


class NoSuchHardwareError(ExecutorError):
    """A gripper-hardware command the fitted gripper does not have (vacuum vs fingers)."""


class ArmBusyError(ExecutorError):
    """A trajectory was sent while another one is still executing."""


class InvalidTrajectoryError(ExecutorError, ValueError):
    """A trajectory that cannot be executed; ``error_code`` is control_msgs' code for it."""

    error_code: int = TrajectoryError.INVALID_GOAL


class InvalidJointsError(InvalidTrajectoryError):
    """A trajectory naming joints the arm does not have (or naming one twice)."""

    error_code: int = TrajectoryError.INVALID_JOINTS

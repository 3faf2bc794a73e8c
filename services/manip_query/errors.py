"""manip_query's exceptions: one root, :class:`ManipQueryError`, with a subclass per failure.

Each class carries the wire error ``code`` (:class:`schemas.codes.ErrorCode`) its ``reply_err``
uses. A well-formed question that has no answer is *not* an error: it gets ``valid_reply: false``.
"""

from __future__ import annotations

from typing import ClassVar

from schemas.codes import ErrorCode
from schemas.errors import ErrorReply


class ManipQueryError(Exception):
    """Root of manip_query's errors: the request cannot be answered as asked."""

    code: ClassVar[str] = ErrorCode.INVALID_REQUEST

    def error_reply(self) -> ErrorReply:
        """The structured error reply for this error."""
        return ErrorReply(code=self.code, message=str(self))


class UnknownObjectError(ManipQueryError):
    """The object ID is not in the object catalogue; the message lists the known ones."""

    code: ClassVar[str] = ErrorCode.UNKNOWN_OBJECT

    def __init__(self, object_id: int, known: str):
        super().__init__(f"unknown object id {object_id}; known objects: {known}")
        self.object_id = object_id


class UnknownGripperError(ManipQueryError):
    """The gripper ID is not in the gripper catalogue; the message lists the known ones."""

    code: ClassVar[str] = ErrorCode.UNKNOWN_GRIPPER

    def __init__(self, gripper_id: int, known: str):
        super().__init__(f"unknown gripper id {gripper_id}; known grippers: {known}")
        self.gripper_id = gripper_id


class InvalidRequestError(ManipQueryError):
    """An unknown query code, or an option that is not a strategy of this gripper and object."""

    code: ClassVar[str] = ErrorCode.INVALID_REQUEST

"""The structured error reply every service sends with ``reply_err``."""

from __future__ import annotations

import msgspec


class ErrorReply(msgspec.Struct):
    """An error: a machine-readable ``code`` (:class:`schemas.codes.ErrorCode`) and a message."""

    code: str
    message: str

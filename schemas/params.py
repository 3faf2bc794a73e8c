"""Parameter store messages: ``params/<name>`` (read), ``params/<name>/set`` (write) and
``params`` (every parameter)."""

from __future__ import annotations

from typing import Any

import msgspec

#: A parameter value: a scalar, a string, or a list/table of them (as TOML allows).
ParamValue = bool | int | float | str | list[Any] | dict[str, Any]


class ParamValueReply(msgspec.Struct):
    """The value of a parameter."""

    name: str
    value: ParamValue


class ParamSetRequest(msgspec.Struct, forbid_unknown_fields=True):
    """A new value for a parameter."""

    value: ParamValue


class ParamTable(msgspec.Struct):
    """Every parameter of a fleet: the reply to a query on ``grabber/<fleet>/params``."""

    params: dict[str, ParamValue]

"""Readable output: code names beside codes, floats rounded, text as text.

:func:`readable` is what a person sees (``--json`` prints the wire values unchanged, apart from
non-ASCII text, which stays as it is). Which integer field carries which code is data:
``interfaces.toml`` beside this module.
"""

from __future__ import annotations

import json
import tomllib
from enum import IntEnum
from functools import cache
from pathlib import Path
from typing import Any

from schemas import codes, keys

#: Decimal places a float keeps in readable output (1 µm, 1 µrad, 1 µs).
DECIMALS = 6
#: Significant digits a float smaller than 10**-DECIMALS keeps.
SMALL_DIGITS = 3

_TABLE = Path(__file__).with_name("interfaces.toml")


class Interface:
    """One service's or action's message types and the code each integer field carries."""

    def __init__(self, name: str, messages: list[str], fields: dict[str, type[IntEnum]]) -> None:
        self.name = name
        self.messages = messages
        self.codes = fields


@cache
def interfaces() -> dict[str, Interface]:
    """Every interface of ``interfaces.toml`` by name (``object_grabber``, ``_action``, …)."""
    data = tomllib.loads(_TABLE.read_text())
    table: dict[str, Interface] = {}
    for name, entry in data.items():
        fields = {field: getattr(codes, enum) for field, enum in entry.get("codes", {}).items()}
        table[name] = Interface(name, list(entry.get("messages", [])), fields)
    return table


def interface_of_key(key: str) -> Interface | None:
    """The interface a key belongs to: ``grabber/ur10/object_grabber`` (or one of its
    ``_action/…`` keys) → ``object_grabber``; None when the table does not know it."""
    chunks = key.split("/")
    if keys.ACTION in chunks:
        chunks = chunks[: chunks.index(keys.ACTION)]
    return interfaces().get(chunks[-1]) if chunks else None


def interface_of_message(message: str) -> Interface | None:
    """The interface a message type belongs to (``ObjectGrabberResult`` → object_grabber)."""
    for interface in interfaces().values():
        if message in interface.messages:
            return interface
    return None


def code_name(enum: type[IntEnum], value: int) -> str:
    """``FAILED_CANNOT_REACH`` for 1 of GrabberReturn; ``?`` for a value it has no name for."""
    try:
        return enum(value).name
    except ValueError:
        return "?"


def named(value: Any, fields: dict[str, type[IntEnum]]) -> Any:
    """``value`` with ``<field>_name`` beside every integer field ``fields`` knows (recursively;
    a list of codes gets a list of names)."""
    if isinstance(value, list):
        return [named(v, fields) for v in value]
    if not isinstance(value, dict):
        return value
    out: dict[str, Any] = {}
    for key, item in value.items():
        out[key] = named(item, fields)
        enum = fields.get(key)
        if enum is None:
            continue
        if isinstance(item, int) and not isinstance(item, bool):
            out[f"{key}_name"] = code_name(enum, item)
        elif isinstance(item, list) and all(isinstance(i, int) for i in item):
            out[f"{key}_names"] = [code_name(enum, i) for i in item]
    return out


def rounded(value: Any) -> Any:
    """Floats rounded to :data:`DECIMALS` places (0.024999999999999998 → 0.025); tiny ones to
    :data:`SMALL_DIGITS` significant digits instead of 0."""
    if isinstance(value, float):
        if value != 0.0 and abs(value) < 10**-DECIMALS:
            return float(f"{value:.{SMALL_DIGITS}g}")
        return round(value, DECIMALS)
    if isinstance(value, list):
        return [rounded(v) for v in value]
    if isinstance(value, dict):
        return {k: rounded(v) for k, v in value.items()}
    return value


def readable(value: Any, key: str | None = None) -> Any:
    """What a person sees of a value published or answered on ``key``: rounded floats, and the
    names of its codes beside them."""
    fields = dict(interfaces()[keys.ACTION].codes) if key and f"/{keys.ACTION}/" in key else {}
    interface = interface_of_key(key) if key else None
    if interface is not None:
        fields.update(interface.codes)
    return rounded(named(value, fields) if fields else value)


def dumps(value: Any, compact: bool) -> str:
    """JSON text: one line when ``compact``, indented otherwise; non-ASCII as it is (≤, not
    ``\\u2264``)."""
    if compact:
        return json.dumps(value, separators=(",", ":"), ensure_ascii=False)
    return json.dumps(value, indent=2, ensure_ascii=False)

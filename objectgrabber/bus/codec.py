"""Wire encodings: msgpack (the SDK's default) and JSON (the CLI, and any Zenoh tool).

A query's encoding picks the decoder and the reply's encoding. Zenoh's example tools send no
encoding: a query with none (or a ``text/*`` one) is taken as JSON.
"""

from __future__ import annotations

import enum
import re
from functools import cache, lru_cache
from typing import Any

import msgspec
import zenoh

MSGPACK = "application/msgpack"
JSON = "application/json"

#: Largest request payload a service decodes [bytes]; larger ones are rejected unread.
MAX_PAYLOAD = 1 << 20


class WireFormat(enum.Enum):
    """The two encodings every service speaks."""

    MSGPACK = MSGPACK
    JSON = JSON


class UnsupportedEncodingError(ValueError):
    """A payload arrived in an encoding that is neither JSON nor msgpack."""


def zenoh_encoding(fmt: WireFormat) -> zenoh.Encoding:
    """The Zenoh encoding of ``fmt``, made once (a string is parsed again at every put or
    query)."""
    return _ENCODINGS[fmt]


@lru_cache(maxsize=4096)
def key_expr(key: str) -> zenoh.KeyExpr | str:
    """``key`` as a Zenoh key expression, parsed once for every query to it (a string key is
    parsed and checked at each query: ~0.07 ms); a key Zenoh refuses stays a string, so that
    the query itself reports it as before."""
    try:
        return zenoh.KeyExpr(key)
    except zenoh.ZError:
        return key


def format_of(encoding: object) -> WireFormat:
    """The wire format for a Zenoh encoding (``None``, text or JSON → JSON; msgpack → msgpack)."""
    text = "" if encoding is None else str(encoding)
    base = text.split(";", 1)[0].strip().lower()
    if base == MSGPACK:
        return WireFormat.MSGPACK
    if base in ("", JSON, "zenoh/bytes", "zenoh/string") or base.startswith("text/"):
        return WireFormat.JSON
    raise UnsupportedEncodingError(f"unsupported encoding {text!r}; use {JSON} or {MSGPACK}")


@cache
def _json_decoder(tp: Any) -> msgspec.json.Decoder[Any]:
    return msgspec.json.Decoder(tp)


@cache
def _msgpack_decoder(tp: Any) -> msgspec.msgpack.Decoder[Any]:
    return msgspec.msgpack.Decoder(tp)


_ENCODINGS = {fmt: zenoh.Encoding(fmt.value) for fmt in WireFormat}
_JSON_ENCODER = msgspec.json.Encoder()
_MSGPACK_ENCODER = msgspec.msgpack.Encoder()


#: A run of digits long enough to be an integer msgpack cannot carry (beyond 64 bits).
_LONG_DIGITS = re.compile(rb"[0-9]{19}")


def decode(data: bytes, tp: Any, fmt: WireFormat) -> Any:
    """Decode ``data`` as ``tp``; an empty payload is an empty object (``{}``).

    JSON carries integers of any size, msgpack only 64-bit ones: a JSON payload holding a larger
    integer is a :class:`msgspec.ValidationError`, so that both encodings accept the same
    messages (and a service can pass on in msgpack whatever it accepted in JSON).
    """
    if fmt is WireFormat.JSON:
        value = _json_decoder(tp).decode(data if data.strip() else b"{}")
        if _LONG_DIGITS.search(data):
            try:
                _MSGPACK_ENCODER.encode(value)
            except OverflowError as exc:
                raise msgspec.ValidationError(
                    "an integer is out of range: integers must fit in 64 bits"
                ) from exc
        return value
    return _msgpack_decoder(tp).decode(data if data else b"\x80")


def encode(value: Any, fmt: WireFormat) -> bytes:
    """Encode a Struct (or any msgspec-encodable value) in ``fmt``."""
    if fmt is WireFormat.JSON:
        return _JSON_ENCODER.encode(value)
    return _MSGPACK_ENCODER.encode(value)

"""``--set SERVICE.OPTION=VALUE``: change one service argument for one run.

``executor.rate=max`` replaces the value of ``--rate`` in the executor's ``args`` (``--rate X`` or
``--rate=X``) or appends ``--rate max``. ``SERVICE.OPTION`` without ``=`` adds the bare flag
``--OPTION``. ``_`` and ``-`` in OPTION match each other when looking for an existing option.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import msgspec

from compose.errors import OverrideError
from compose.fleet import FleetSpec


@dataclass(frozen=True)
class Override:
    """One parsed ``--set``."""

    service: str
    option: str
    value: str | None


def parse_override(text: str) -> Override:
    """Parse ``SERVICE.OPTION[=VALUE]``; :class:`OverrideError` if malformed."""
    target, eq, value = text.partition("=")
    service, dot, option = target.partition(".")
    option = option.lstrip("-")
    if not dot or not service or not option:
        raise OverrideError(
            f"--set {text!r}: expected SERVICE.OPTION=VALUE, e.g. executor.rate=max"
        )
    return Override(service, option, value if eq else None)


def apply_to_args(args: Sequence[str], option: str, value: str | None) -> list[str]:
    """``args`` with ``--option`` set to ``value`` (replaced in place, else appended)."""
    spellings = {f"--{option}", f"--{option.replace('_', '-')}", f"--{option.replace('-', '_')}"}
    out = list(args)
    for i, arg in enumerate(out):
        name, eq, _ = arg.partition("=")
        if name not in spellings:
            continue
        if eq:
            out[i] = f"{name}={value}" if value is not None else name
        elif value is not None:
            has_value = i + 1 < len(out) and not out[i + 1].startswith("--")
            if has_value:
                out[i + 1] = value
            else:
                out.insert(i + 1, value)
        return out
    return [*out, f"--{option}", *([value] if value is not None else [])]


def apply_overrides(spec: FleetSpec, overrides: Iterable[str | Override]) -> FleetSpec:
    """A copy of ``spec`` with every override applied; unknown service → :class:`OverrideError`."""
    services = {name: msgspec.structs.replace(svc) for name, svc in spec.services.items()}
    for item in overrides:
        ov = parse_override(item) if isinstance(item, str) else item
        if ov.service not in services:
            raise OverrideError(
                f"--set {ov.service}.{ov.option}: fleet {spec.name!r} has no service "
                f"{ov.service!r}; its services: {', '.join(services)}"
            )
        svc = services[ov.service]
        services[ov.service] = msgspec.structs.replace(
            svc, args=apply_to_args(svc.args, ov.option, ov.value)
        )
    return msgspec.structs.replace(spec, services=services)

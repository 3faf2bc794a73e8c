"""Fleet files (``compose/<fleet>.toml``): which robot, which services, parameters and world."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Literal

import msgspec

from objectgrabber.bus.session import DEFAULT_ENDPOINT

COMPOSE_DIR = Path(__file__).resolve().parent


class FleetError(Exception):
    """A fleet file is missing or malformed."""


class RouterSpec(msgspec.Struct, forbid_unknown_fields=True):
    """The fleet's router: where services connect, and other routers to link to."""

    endpoint: str = DEFAULT_ENDPOINT
    peers: list[str] = []
    #: Extra Zenoh configuration for the router (JSON paths → values), e.g. access control.
    config: dict[str, Any] = {}


class ServiceSpec(msgspec.Struct, forbid_unknown_fields=True):
    """One service process: ``python -m <module> --fleet F <args>``."""

    module: str
    args: list[str] = []
    depends: list[str] = []
    restart: Literal["on-failure", "never"] = "on-failure"
    #: Longest wait for the service's liveliness token [s].
    ready_timeout: float = 30.0
    #: Restarts allowed before the service is marked failed.
    max_restarts: int = 3


class FleetSpec(msgspec.Struct, forbid_unknown_fields=True):
    """A fleet: a robot and the services that drive it."""

    name: str
    robot: str
    services: dict[str, ServiceSpec]
    description: str = ""
    world: str = "cafe_table"
    router: RouterSpec = msgspec.field(default_factory=RouterSpec)
    params: dict[str, Any] = {}
    path: str = ""

    def start_order(self) -> list[str]:
        """Service names in dependency order (each after everything it depends on)."""
        order: list[str] = []
        visiting: set[str] = set()

        def visit(name: str, chain: tuple[str, ...]) -> None:
            if name in order:
                return
            if name in visiting:
                raise FleetError(f"{self.name}: dependency cycle {' -> '.join((*chain, name))}")
            if name not in self.services:
                raise FleetError(
                    f"{self.name}: {chain[-1] if chain else '?'} depends on unknown service "
                    f"{name!r}; services: {', '.join(self.services)}"
                )
            visiting.add(name)
            for dep in self.services[name].depends:
                visit(dep, (*chain, name))
            visiting.discard(name)
            order.append(name)

        for name in self.services:
            visit(name, ())
        return order


def known_fleets() -> list[str]:
    """Names of the fleet files shipped in ``compose/``."""
    return sorted(p.stem for p in COMPOSE_DIR.glob("*.toml"))


def fleet_path(name_or_path: str) -> Path:
    """A fleet file by name (``ur10``) or by path."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml" and candidate.is_file():
        return candidate.resolve()
    path = COMPOSE_DIR / f"{name_or_path}.toml"
    if not path.is_file():
        raise FleetError(
            f"unknown fleet {name_or_path!r}; known fleets: {', '.join(known_fleets())} "
            "(or give a path to a fleet file)"
        )
    return path


def load_fleet(name_or_path: str) -> FleetSpec:
    """Load a fleet file by name or path; raise :class:`FleetError` saying what is wrong."""
    path = fleet_path(name_or_path)
    try:
        spec = msgspec.convert(tomllib.loads(path.read_text()), FleetSpec)
    except (tomllib.TOMLDecodeError, msgspec.ValidationError) as exc:
        raise FleetError(f"{path}: {exc}") from exc
    spec.path = str(path)
    spec.start_order()
    return spec

"""Fleet files (``compose/<fleet>.toml``): which robot, which services, parameters and world.

Optional: ``[security]`` (credentials, TLS files, access control; turned into Zenoh settings by
:mod:`compose.security`) and ``[hosts.<name>]`` with a ``host`` per service, for a fleet whose
services run on several machines (each machine's supervisor runs its :meth:`FleetSpec.part`).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Literal

import msgspec

from objectgrabber.bus.session import DEFAULT_ENDPOINT
from schemas import keys

COMPOSE_DIR = Path(__file__).resolve().parent


class FleetError(Exception):
    """A fleet file is missing or malformed."""


class RouterSpec(msgspec.Struct, forbid_unknown_fields=True):
    """The fleet's router: where services connect, and other routers to link to."""

    endpoint: str = DEFAULT_ENDPOINT
    peers: list[str] = []
    #: Extra Zenoh configuration for the router (JSON paths → values), e.g. access control.
    config: dict[str, Any] = {}


class SubjectSpec(msgspec.Struct, forbid_unknown_fields=True):
    """A client as the router identifies it; a list matches any of its values, and every
    non-empty list must match (an empty subject matches every client)."""

    #: Zenoh user/password login names.
    users: list[str] = []
    #: The router's network interfaces the client connects through (``lo``: this machine).
    interfaces: list[str] = []
    #: Common names of client certificates (mutual TLS).
    cert_common_names: list[str] = []


#: What untrusted clients may never call unless a fleet file lists its own ``calls`` (it is
#: added to the file's ``restricted``): what moves the hardware directly (the executor's
#: trajectories, the vacuum, the fingers) and cancelling goals (``cancel_goal`` with ``""``
#: stops everyone's; a client's own goals stop when its session closes).
DEFAULT_RESTRICTED = (
    f"{keys.FOLLOW_JOINT_TRAJECTORY}/**",
    keys.hw(keys.VACUUM),
    keys.hw(keys.FINGERS),
    *(
        keys.action_key(a, keys.CANCEL_GOAL)
        for a in (keys.COORDINATOR, keys.OBJECT_GRABBER, keys.CART_MOVE)
    ),
)


class AccessSpec(msgspec.Struct, forbid_unknown_fields=True):
    """Access control on the fleet's router (Zenoh ACL, compiled as default-deny).

    ``trusted`` subjects may do everything (the fleet's own ``security.user`` always is).
    Everyone else may call ``calls`` minus ``restricted`` (keys relative to ``grabber/<fleet>/``;
    with the default ``calls``, :data:`DEFAULT_RESTRICTED` is restricted too), subscribe to the
    fleet's publications and see its liveliness tokens, and nothing else.
    """

    trusted: list[SubjectSpec] = []
    restricted: list[str] = []
    #: What untrusted clients may call; None: every call of the standard services.
    calls: list[str] | None = None


class SecuritySpec(msgspec.Struct, forbid_unknown_fields=True):
    """Credentials and TLS files (paths relative to the fleet file) and access control."""

    #: Router: Zenoh's user/password dictionary (``user:password`` lines); enables login.
    users_file: str = ""
    #: The user the supervisor, its services and its router (towards its peers) log in as.
    user: str = ""
    #: A file whose first line is that user's password.
    password_file: str = ""
    #: TLS: the CA certificate that signed the routers' (and, with mtls, the clients') certs.
    ca: str = ""
    #: TLS: this host's certificate and key: its router listens with them, and with mtls its
    #: services and router present them. Its SAN must hold the endpoint's address.
    certificate: str = ""
    key: str = ""
    #: Mutual TLS: the router requires a client certificate signed by ``ca``.
    mtls: bool = False
    access: AccessSpec | None = None

    def __post_init__(self) -> None:
        if bool(self.users_file) != bool(self.user) or bool(self.user) != bool(self.password_file):
            raise ValueError(
                "security: users_file, user and password_file go together (the router checks "
                "logins against users_file; the fleet's own processes log in as user); got "
                f"users_file={self.users_file!r}, user={self.user!r}, "
                f"password_file={self.password_file!r}"
            )
        if bool(self.certificate) != bool(self.key):
            raise ValueError("security: certificate and key go together")
        if self.mtls and not self.ca:
            raise ValueError("security: mtls needs ca (and a certificate, here or per host)")

    @property
    def enabled(self) -> bool:
        """Whether the section asks for anything at all."""
        return bool(self.user or self.ca or self.certificate or self.access)


class HostSpec(msgspec.Struct, forbid_unknown_fields=True):
    """One machine of a fleet that spans hosts: where its router listens."""

    endpoint: str
    #: TLS: this host's certificate and key, instead of ``security.certificate`` / ``key``.
    certificate: str = ""
    key: str = ""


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
    #: Which of the fleet's ``[hosts]`` runs it (default: the first host).
    host: str = ""


class FleetSpec(msgspec.Struct, forbid_unknown_fields=True):
    """A fleet: a robot and the services that drive it."""

    name: str
    robot: str
    services: dict[str, ServiceSpec]
    description: str = ""
    world: str = "cafe_table"
    router: RouterSpec = msgspec.field(default_factory=RouterSpec)
    params: dict[str, Any] = {}
    #: Parameters read once at start-up (object_grabber's ``gripper_id``): refused by
    #: ``params/<name>/set`` while the fleet runs, so a read never disagrees with their use.
    read_only_params: list[str] = msgspec.field(default_factory=lambda: ["gripper_id"])
    security: SecuritySpec = msgspec.field(default_factory=SecuritySpec)
    hosts: dict[str, HostSpec] = {}
    path: str = ""
    #: Set by :meth:`part`: the host this spec is the part of, and the services (→ their host)
    #: that run elsewhere; dependencies on them are met by their liveliness tokens.
    host: str = ""
    remote: dict[str, str] = {}

    def host_of(self, service: str) -> str:
        """The host that runs ``service`` ("" when the fleet has no ``[hosts]``)."""
        if service in self.remote:
            return self.remote[service]
        if not self.hosts:
            return ""
        return self.services[service].host or next(iter(self.hosts))

    def part(self, host: str) -> FleetSpec:
        """The part of a multi-host fleet that ``host`` runs: its services, its router listening
        on its endpoint and connecting to the routers of the hosts listed before it (so every
        pair is linked once, by the later host) plus ``router.peers``."""
        if host not in self.hosts:
            raise FleetError(
                f"{self.name}: unknown host {host!r}; hosts: {', '.join(self.hosts) or 'none'}"
            )
        mine = {n: s for n, s in self.services.items() if self.host_of(n) == host}
        remote = {n: self.host_of(n) for n in self.services if n not in mine}
        names = list(self.hosts)
        peers = [self.hosts[n].endpoint for n in names[: names.index(host)]]
        router = msgspec.structs.replace(
            self.router,
            endpoint=self.hosts[host].endpoint,
            peers=[*peers, *(p for p in self.router.peers if p not in peers)],
        )
        spec = msgspec.structs.replace(self, services=mine, router=router, host=host, remote=remote)
        spec.start_order()
        return spec

    def start_order(self) -> list[str]:
        """Service names in dependency order (each after everything it depends on; a
        dependency that runs on another host is not started here)."""
        order: list[str] = []
        visiting: set[str] = set()

        def visit(name: str, chain: tuple[str, ...]) -> None:
            if name in order or (chain and name in self.remote):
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
    _check_hosts(spec)
    return spec


def _check_hosts(spec: FleetSpec) -> None:
    named = {n: s.host for n, s in spec.services.items() if s.host}
    if spec.host or spec.remote:
        raise FleetError(f"{spec.path}: host and remote are set by the supervisor, not the file")
    for service, host in named.items():
        if host not in spec.hosts:
            raise FleetError(
                f"{spec.path}: service {service!r} runs on unknown host {host!r}; hosts: "
                f"{', '.join(spec.hosts) or 'none (add [hosts.<name>] tables)'}"
            )

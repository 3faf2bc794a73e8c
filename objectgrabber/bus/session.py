"""Zenoh sessions: router or client mode, loopback endpoints, scouting and gossip always off.

The endpoint comes from a flag or ``GRABBER_ZENOH_CONNECT`` (comma-separated), default
``tcp/127.0.0.1:7447``. Nothing listens on or connects to anything the caller did not name.
Credentials (user/password, TLS) come from the file ``GRABBER_ZENOH_CONFIG`` names; a router that
refuses a client raises :class:`~objectgrabber.bus.errors.AccessDeniedError`, not a bare
"unable to connect".
"""

from __future__ import annotations

import json
import os
import re
import socket
from collections.abc import Sequence
from typing import Any

import zenoh

from objectgrabber.bus.errors import AccessDeniedError, NoRouterError, ZenohRuntimeError

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
ENDPOINT_ENV = "GRABBER_ZENOH_CONNECT"
#: Extra Zenoh configuration (a JSON5 object file) merged into every session, e.g. credentials.
CONFIG_ENV = "GRABBER_ZENOH_CONFIG"
#: Zenoh's shared-memory transport. It is off unless a session asks for it: an idle session with
#: it on costs ten times the CPU of one without (0.13–0.15 % of a core against 0.012–0.016 %,
#: Zenoh's shared-memory upkeep), and only the processes that pass depth images (~0.6 MB) gain
#: from it (docs/performance.md).
SHARED_MEMORY = "transport/shared_memory/enabled"
#: How long a refused session's endpoints are probed with a plain TCP connect [s].
PROBE_TIMEOUT = 0.5
#: Zenoh's own setting of its thread pools, read once at the first session of a process.
RUNTIME_ENV = "ZENOH_RUNTIME"


def _open(conf: zenoh.Config) -> zenoh.Session:
    """``zenoh.open``, with a ``ZENOH_RUNTIME`` that does not parse reported as
    :class:`ZenohRuntimeError` instead of Zenoh's panic (a ``BaseException``)."""
    try:
        return zenoh.open(conf)
    except BaseException as exc:  # Zenoh's panic is no Exception; anything else goes on as is
        runtime = os.environ.get(RUNTIME_ENV)
        if type(exc).__name__ != "PanicException" or runtime is None:
            raise
        text = str(exc)
        parsed = re.search(r"code: (.*?), span:", text)  # Zenoh's parser names what it wanted
        detail = parsed.group(1) if parsed else (text.splitlines() or [""])[0][:120]
        raise ZenohRuntimeError(runtime, detail) from exc


def default_endpoints() -> list[str]:
    """Endpoints from ``GRABBER_ZENOH_CONNECT`` or the default loopback one."""
    raw = os.environ.get(ENDPOINT_ENV, "").strip()
    return [e.strip() for e in raw.split(",") if e.strip()] or [DEFAULT_ENDPOINT]


def _base_config(
    mode: str, extra: dict[str, Any] | None, shared_memory: bool = False
) -> zenoh.Config:
    path = os.environ.get(CONFIG_ENV)
    conf = zenoh.Config.from_file(path) if path else zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5(SHARED_MEMORY, json.dumps(shared_memory))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    # Reconnect quickly after a router restart (the default backs off to several seconds).
    conf.insert_json5(
        "connect/retry",
        json.dumps({"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 1.5}),
    )
    for key, value in (extra or {}).items():
        conf.insert_json5(key, json.dumps(value))
    return conf


def client_config(
    endpoints: Sequence[str] | None = None,
    extra: dict[str, Any] | None = None,
    shared_memory: bool = False,
) -> zenoh.Config:
    """Configuration of a client session connecting to ``endpoints`` (default: see module);
    ``shared_memory``: with Zenoh's shared-memory transport (see :data:`SHARED_MEMORY`)."""
    conf = _base_config("client", extra, shared_memory)
    conf.insert_json5("connect/endpoints", json.dumps(list(endpoints or default_endpoints())))
    conf.insert_json5("listen/endpoints", "[]")
    return conf


def router_config(
    listen: Sequence[str] | None = None,
    connect: Sequence[str] = (),
    extra: dict[str, Any] | None = None,
    shared_memory: bool = True,
) -> zenoh.Config:
    """Configuration of a router listening on ``listen``, linked to the routers in ``connect``
    (with the shared-memory transport by default: it forwards what the executor sends in it)."""
    conf = _base_config("router", extra, shared_memory)
    conf.insert_json5("listen/endpoints", json.dumps(list(listen or default_endpoints())))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    # A router keeps trying its peers; it must not exit because one is not up yet.
    conf.insert_json5("connect/exit_on_failure", "false")
    return conf


def open_client(
    endpoints: Sequence[str] | None = None,
    extra: dict[str, Any] | None = None,
    shared_memory: bool = False,
) -> zenoh.Session:
    """Open a client session (``shared_memory``: see :data:`SHARED_MEMORY`); raise
    :class:`NoRouterError` if no router answers."""
    eps = list(endpoints or default_endpoints())
    conf = client_config(eps, extra, shared_memory)
    try:
        return _open(conf)
    except zenoh.ZError as exc:
        # Zenoh says the same for "nothing listens" and "the router refused us": tell them apart.
        accepting = [ep for ep in eps if _accepts_tcp(ep)]
        if accepting:
            raise AccessDeniedError(accepting, _credentials_hint(conf, accepting)) from exc
        raise NoRouterError(eps, str(exc).split(" at /", 1)[0].rstrip(". ")) from exc


def _accepts_tcp(endpoint: str) -> bool:
    """Whether something accepts a TCP connection at a ``tcp/`` or ``tls/`` endpoint."""
    proto, _, address = endpoint.partition("/")
    if proto not in ("tcp", "tls"):
        return False
    address = address.split("#", 1)[0].split("?", 1)[0]
    host, _, port = address.rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=PROBE_TIMEOUT):
            return True
    except (OSError, ValueError):
        return False


def _setting(conf: zenoh.Config, key: str) -> Any:
    return json.loads(conf.get_json(key))


def _credentials_hint(conf: zenoh.Config, endpoints: Sequence[str]) -> str:
    """What this client presents, to tell a missing credential from a wrong one."""
    user = _setting(conf, "transport/auth/usrpwd/user")
    parts = [f"user {user!r}" if user else "no user/password"]
    if any(ep.startswith("tls/") for ep in endpoints):
        ca = _setting(conf, "transport/link/tls/root_ca_certificate")
        cert = _setting(conf, "transport/link/tls/connect_certificate")
        parts.append(f"TLS CA {ca}" if ca else "no TLS CA certificate")
        parts.append(f"client certificate {cert}" if cert else "no client certificate (mTLS)")
    else:
        parts.append("a tcp/ endpoint (a router with TLS needs tls/)")
    return "this client: " + ", ".join(parts)


def open_router(
    listen: Sequence[str] | None = None,
    connect: Sequence[str] = (),
    extra: dict[str, Any] | None = None,
    shared_memory: bool = True,
) -> zenoh.Session:
    """Open a router session (the Python wheel has no ``zenohd``)."""
    return _open(router_config(listen, connect, extra, shared_memory))

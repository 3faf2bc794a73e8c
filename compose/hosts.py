"""Which host of a multi-host fleet this machine is: ``$GRABBER_HOST``, else the one whose
router endpoint address belongs to one of this machine's network interfaces."""

from __future__ import annotations

import ipaddress
import os

import psutil

from compose.fleet import FleetError, FleetSpec

HOST_ENV = "GRABBER_HOST"


def endpoint_address(endpoint: str) -> str:
    """The address part of ``proto/address:port[?...][#...]`` (brackets of IPv6 removed)."""
    address = endpoint.partition("/")[2].split("#", 1)[0].split("?", 1)[0]
    return address.rpartition(":")[0].strip("[]")


def local_addresses() -> set[str]:
    """Every IP address of this machine's interfaces (in this network namespace)."""
    return {
        str(ipaddress.ip_address(a.address.split("%", 1)[0]))
        for addrs in psutil.net_if_addrs().values()
        for a in addrs
        if a.family.name in ("AF_INET", "AF_INET6")
    }


def choose_host(spec: FleetSpec, host: str | None = None) -> str:
    """``host``, else ``$GRABBER_HOST``, else the only host whose endpoint is a local address."""
    chosen = host or os.environ.get(HOST_ENV, "").strip()
    listing = ", ".join(f"{n} ({h.endpoint})" for n, h in spec.hosts.items())
    if chosen:
        if chosen not in spec.hosts:
            raise FleetError(f"{spec.name}: unknown host {chosen!r}; hosts: {listing}")
        return chosen
    mine = local_addresses()
    matches = [n for n, h in spec.hosts.items() if endpoint_address(h.endpoint) in mine]
    if len(matches) == 1:
        return matches[0]
    why = "several hosts' addresses are" if matches else "no host's address is"
    raise FleetError(
        f"{spec.name}: which host is this? {why} on this machine (hosts: {listing}); "
        f"set {HOST_ENV}=NAME"
    )

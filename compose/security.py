"""A fleet file's ``[security]`` as Zenoh settings: for its router, its clients and its ACL.

Settings are ``{JSON path: value}`` (what ``objectgrabber.bus.session.client_config(extra=...)``
and ``python -m compose.router --config`` take). Paths in the fleet file are relative to its
folder. The access control is compiled as *default deny*: with Zenoh's default-allow model a
deny on ``grabber/F/sim/**`` does not match a query on ``grabber/F/**``, which then reaches (and
runs) ``sim/reset`` even when its reply is dropped; with default deny a wildcard query passes
only where it falls inside an allowed key. See docs/security.md.

``python -m compose.security client-config FLEET [-o FILE]`` writes a client configuration
(credentials, CA, client certificate) for ``GRABBER_ZENOH_CONFIG``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import zenoh

from compose.fleet import DEFAULT_RESTRICTED, AccessSpec, FleetError, FleetSpec, SubjectSpec
from schemas import keys

USER = "transport/auth/usrpwd/user"
PASSWORD = "transport/auth/usrpwd/password"
DICTIONARY = "transport/auth/usrpwd/dictionary_file"
TLS = "transport/link/tls"

#: Every message kind Zenoh's ACL knows.
ALL_MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
)
#: Every call (query key, relative to ``grabber/<fleet>/``) the standard services answer.
STANDARD_CALLS: tuple[str, ...] = (
    keys.MANIP_QUERY,
    keys.GRIPPER,
    keys.FRAMES,
    keys.PARAMS,
    keys.param_pattern(),
    keys.param_set_pattern(),
    *(keys.action_key(a, part) for a in keys.ACTIONS for part in keys.ACTION_CALLS),
    *(keys.action_key(a, keys.STATUS) for a in keys.ACTIONS),
    f"{keys.NODE}/*",
    *(keys.sim(op) for op in keys.SIM_OPERATIONS),
    *(keys.hw(op) for op in keys.HW_OPERATIONS),
    f"{keys.SUPERVISOR}/**",
)


class SecurityConfigError(FleetError):
    """The ``[security]`` section cannot be turned into a working configuration."""


# ------------------------------------------------------------------ files


def fleet_file_path(spec: FleetSpec, value: str, what: str) -> str:
    """``value`` as an absolute path (relative to the fleet file's folder); it must exist."""
    base = Path(spec.path).parent if spec.path else Path.cwd()
    path = (base / Path(value).expanduser()).resolve()
    if not path.is_file():
        raise SecurityConfigError(f"{spec.path}: security.{what}: no such file {path}")
    return str(path)


def read_password(spec: FleetSpec) -> str:
    """The first line of ``security.password_file``."""
    path = fleet_file_path(spec, spec.security.password_file, "password_file")
    lines = Path(path).read_text().splitlines()
    if not lines or not lines[0]:
        raise SecurityConfigError(f"{spec.path}: security.password_file {path} is empty")
    return lines[0]


def host_certificate(spec: FleetSpec) -> tuple[str, str]:
    """This host's certificate and key (``[hosts.<host>]`` first, then ``[security]``)."""
    host = spec.hosts.get(spec.host) if spec.host else None
    if host is not None and host.certificate:
        pair = (host.certificate, host.key)
        where = f"hosts.{spec.host}"
    else:
        pair = (spec.security.certificate, spec.security.key)
        where = "security"
    if not pair[0]:
        return "", ""
    if not pair[1]:
        raise SecurityConfigError(f"{spec.path}: {where}: certificate without key")
    return (
        fleet_file_path(spec, pair[0], "certificate"),
        fleet_file_path(spec, pair[1], "key"),
    )


# --------------------------------------------------------------- settings


def client_settings(spec: FleetSpec) -> dict[str, Any]:
    """Settings of the fleet's own client sessions (supervisor, services): login, CA, mTLS."""
    sec = spec.security
    out: dict[str, Any] = {}
    if sec.user:
        out[USER] = sec.user
        out[PASSWORD] = read_password(spec)
    if sec.ca:
        out[f"{TLS}/root_ca_certificate"] = fleet_file_path(spec, sec.ca, "ca")
    if sec.mtls:
        out[f"{TLS}/enable_mtls"] = True
        cert, key = host_certificate(spec)
        if cert:  # else (a user's client): they add their own
            out[f"{TLS}/connect_certificate"] = cert
            out[f"{TLS}/connect_private_key"] = key
    return out


def router_settings(spec: FleetSpec, fleet: str | None = None) -> dict[str, Any]:
    """Settings of the router a supervisor starts for ``spec`` (a host's part, if it has
    hosts): the login dictionary, its own login and certificates towards its peers, TLS
    listening, mutual TLS and access control for fleet ``fleet`` (default: the spec's name)."""
    sec = spec.security
    out = client_settings(spec)
    if sec.users_file:
        out[DICTIONARY] = fleet_file_path(spec, sec.users_file, "users_file")
    cert, key = host_certificate(spec)
    if cert:
        out[f"{TLS}/listen_certificate"] = cert
        out[f"{TLS}/listen_private_key"] = key
    elif sec.mtls:
        raise SecurityConfigError(
            f"{spec.path}: security.mtls but this host has no certificate (security.certificate "
            "/ key, or hosts.<name>.certificate / key)"
        )
    if sec.access is not None:
        if spec.router.peers and not any(
            t.interfaces or t.cert_common_names for t in sec.access.trusted
        ):
            raise SecurityConfigError(
                f"{spec.path}: security.access on a router linked to other routers needs "
                "them trusted by certificate (mtls, trusted cert_common_names) or interface: "
                "a user/password login identifies only the router that connects, not the one "
                "it connects to"
            )
        out["access_control"] = access_control(sec.access, fleet or spec.name, sec.user)
    return out


def check_endpoints(spec: FleetSpec, endpoints: Sequence[str], listening: bool) -> None:
    """Raise if ``tls/`` endpoints lack the files they need (``listening``: our router's)."""
    tls = [e for e in endpoints if e.startswith("tls/")]
    if not tls:
        return
    if not spec.security.ca:
        raise SecurityConfigError(
            f"{spec.path}: endpoint {tls[0]} is TLS but security.ca is not set (the CA "
            "certificate clients verify the router with)"
        )
    if listening and not host_certificate(spec)[0]:
        raise SecurityConfigError(
            f"{spec.path}: our router listens on {tls[0]} but has no certificate "
            "(security.certificate / key, or hosts.<name>.certificate / key)"
        )


# ------------------------------------------------------------ access control


def allowed_calls(access: AccessSpec) -> list[str]:
    """``calls`` minus what ``restricted`` covers; by default :data:`STANDARD_CALLS` minus
    ``restricted`` and :data:`compose.fleet.DEFAULT_RESTRICTED` (moving the hardware directly,
    cancelling goals)."""
    if access.calls is not None:
        calls, restricted = list(access.calls), list(access.restricted)
    else:
        calls, restricted = list(STANDARD_CALLS), [*DEFAULT_RESTRICTED, *access.restricted]
    out: list[str] = []
    for call in calls:
        ke = zenoh.KeyExpr(call)
        hits = [r for r in restricted if zenoh.KeyExpr(r).intersects(ke)]
        if not hits:
            out.append(call)
        elif not any(zenoh.KeyExpr(r).includes(ke) for r in hits):
            raise SecurityConfigError(
                f"security.access: restricted {hits[0]!r} covers only part of the call "
                f"{call!r}; list what untrusted clients may call in `calls` instead"
            )
    return out


def _subject(ident: str, subject: SubjectSpec) -> dict[str, Any]:
    out: dict[str, Any] = {"id": ident}
    if subject.users:
        out["usernames"] = list(subject.users)
    if subject.interfaces:
        out["interfaces"] = list(subject.interfaces)
    if subject.cert_common_names:
        out["cert_common_names"] = list(subject.cert_common_names)
    return out


def access_control(access: AccessSpec, fleet: str, own_user: str = "") -> dict[str, Any]:
    """Zenoh's ``access_control`` for fleet ``fleet``: trusted subjects may do everything;
    everyone else may query ``allowed_calls``, get their replies, subscribe to
    ``grabber/<fleet>/**`` and see its liveliness tokens (no put, no queryable, no token)."""
    trusted = list(access.trusted)
    if own_user:
        trusted.append(SubjectSpec(users=[own_user]))
    if not trusted:
        raise SecurityConfigError(
            "security.access: nobody is trusted, so the fleet's own services could not serve; "
            "set security.user (it is trusted) or list trusted subjects"
        )
    if any(not (t.users or t.interfaces or t.cert_common_names) for t in trusted):
        raise SecurityConfigError(
            "security.access: an empty trusted subject would trust every client"
        )
    prefix = keys.fleet_prefix(fleet)
    calls = [f"{prefix}/{c}" for c in allowed_calls(access)]
    both = ["ingress", "egress"]
    rules: list[dict[str, Any]] = [
        _rule("everything", ALL_MESSAGES, both, ["**"]),
        _rule(
            "watch",
            ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            ["ingress"],
            [f"{prefix}/**"],
        ),
        _rule("receive", ["put", "delete", "liveliness_token"], ["egress"], [f"{prefix}/**"]),
    ]
    if calls:
        rules += [
            _rule("calls", ["query"], ["ingress"], calls),
            _rule("replies", ["reply"], ["egress"], calls),
        ]
    subjects = [_subject(f"trusted-{i}", t) for i, t in enumerate(trusted)]
    subjects.append({"id": "everyone"})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": [
            {
                "id": "trusted",
                "rules": ["everything"],
                "subjects": [s["id"] for s in subjects[:-1]],
            },
            {"id": "everyone", "rules": [r["id"] for r in rules[1:]], "subjects": ["everyone"]},
        ],
    }


def _rule(ident: str, messages: Sequence[str], flows: list[str], key_exprs: list[str]) -> Any:
    return {
        "id": ident,
        "messages": list(messages),
        "flows": flows,
        "permission": "allow",
        "key_exprs": key_exprs,
    }


# --------------------------------------------------------------- writing


def nested(settings: Mapping[str, Any]) -> dict[str, Any]:
    """``{"a/b": 1}`` → ``{"a": {"b": 1}}``."""
    out: dict[str, Any] = {}
    for path, value in settings.items():
        node = out
        *parents, leaf = path.split("/")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return out


def config_text(settings: Mapping[str, Any], base_file: str | None = None) -> str:
    """A Zenoh configuration (JSON5) of ``settings``, merged into ``base_file`` if given."""
    if not base_file:
        return json.dumps(nested(settings), indent=2)
    conf = zenoh.Config.from_file(base_file)
    for path, value in settings.items():
        conf.insert_json5(path, json.dumps(value))
    return str(conf)


def write_private(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` readable by its owner only (it may hold a password)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.fchmod(fd, 0o600)
    with os.fdopen(fd, "w") as out:
        out.write(text)


def main(argv: Sequence[str] | None = None) -> int:
    """``client-config``: a Zenoh client configuration for ``GRABBER_ZENOH_CONFIG``."""
    from compose.fleet import load_fleet

    parser = argparse.ArgumentParser(prog="python -m compose.security", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("client-config", help="write a client configuration for FLEET")
    p.add_argument("fleet", help="fleet name or fleet file")
    p.add_argument("--user", help="log in as USER (default: the fleet's security.user)")
    p.add_argument("--password-file", help="USER's password (first line)")
    p.add_argument("--certificate", help="client certificate for mutual TLS (and --key)")
    p.add_argument("--key", help="its private key")
    p.add_argument("-o", "--output", help="file to write (mode 600); default: stdout")
    args = parser.parse_args(argv)
    try:
        spec = load_fleet(args.fleet)
        settings = client_settings(spec)
    except FleetError as exc:
        print(f"compose.security: {exc}", file=sys.stderr)
        return 2
    if args.user:
        if not args.password_file:
            parser.error("--user needs --password-file")
        settings[USER] = args.user
        settings[PASSWORD] = Path(args.password_file).read_text().splitlines()[0]
    if args.certificate:
        if not args.key:
            parser.error("--certificate needs --key")
        settings[f"{TLS}/enable_mtls"] = True
        settings[f"{TLS}/connect_certificate"] = str(Path(args.certificate).resolve())
        settings[f"{TLS}/connect_private_key"] = str(Path(args.key).resolve())
    text = config_text(settings)
    if args.output:
        write_private(Path(args.output), text + "\n")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

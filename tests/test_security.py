"""Security of one machine's fleet: loopback-only by default, user/password login, TLS and
mutual TLS, access control (wildcard queries included), our own error for a refused client.

Certificates are made at run time (``tls_certs``, Debian's openssl); every fleet runs on a
free loopback port.
"""

from __future__ import annotations

import json
import os
import secrets
import socket
import stat
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import msgspec
import psutil
import pytest
import zenoh
from tls_certs import make_certificates

from compose.errors import SupervisorError
from compose.fleet import AccessSpec, FleetError, SubjectSpec, load_fleet
from compose.security import (
    PASSWORD,
    STANDARD_CALLS,
    USER,
    SecurityConfigError,
    access_control,
    allowed_calls,
    router_settings,
)
from compose.supervisor import Supervisor
from compose.testing import Fleet, free_port
from objectgrabber.bus.errors import AccessDeniedError, NoRouterError, NoServiceError
from objectgrabber.bus.service import ServiceClient
from objectgrabber.bus.session import open_client, open_router
from objectgrabber.sdk import SimClient

ROOT = Path(__file__).resolve().parent.parent
CLI = (sys.executable, "-m", "objectgrabber.cli.main")
TLS = "transport/link/tls"
LIGHT_SERVICES = """
[params]
gripper_id = 1
[services.params]
module = "services.params"
[services.frames]
module = "services.frames"
"""


def login(user: str, password: str) -> dict[str, Any]:
    """Client settings that log in as ``user``."""
    return {USER: user, PASSWORD: password}


def write_users(folder: Path, *users: str) -> dict[str, str]:
    """``users.txt`` (Zenoh's dictionary) and ``<user>.pw`` files; returns user → password."""
    passwords = {u: secrets.token_urlsafe(12) for u in users}
    (folder / "users.txt").write_text("".join(f"{u}:{p}\n" for u, p in passwords.items()))
    for user, password in passwords.items():
        (folder / f"{user}.pw").write_text(password + "\n")
    return passwords


def call(session: zenoh.Session, key: str, payload: Any = None, timeout: float = 3.0) -> list[Any]:
    """Every ok reply (JSON-decoded) to a query on ``key``; error replies raise."""
    kwargs: dict[str, Any] = {"timeout": timeout, "encoding": zenoh.Encoding.APPLICATION_JSON}
    if payload is not None:
        kwargs["payload"] = json.dumps(payload).encode()
    out = []
    for reply in session.get(key, **kwargs):
        if reply.ok is None:
            raise AssertionError(f"{key}: error reply {reply.err.payload.to_bytes()!r}")
        out.append((str(reply.ok.key_expr), json.loads(reply.ok.payload.to_bytes())))
    return out


def cli(*args: str, config: Path | None = None) -> subprocess.CompletedProcess[str]:
    """``grabber ARGS`` with ``GRABBER_ZENOH_CONFIG`` = ``config`` (or none); bounded."""
    env = {k: v for k, v in os.environ.items() if k != "GRABBER_ZENOH_CONFIG"}
    if config is not None:
        env["GRABBER_ZENOH_CONFIG"] = str(config)
    return subprocess.run(
        [*CLI, *args], env=env, capture_output=True, text=True, timeout=30, cwd=ROOT
    )


# ------------------------------------------------------------ loopback only


def test_by_default_everything_stays_on_loopback(tmp_path: Path) -> None:
    """The router a supervisor starts listens on 127.0.0.1 only; nothing else listens."""
    path = tmp_path / "lo.toml"
    path.write_text('name = "lo"\nrobot = "ur10"\n' + LIGHT_SERVICES)
    with Fleet(str(path)) as fleet:
        port = int(fleet.endpoint.rsplit(":", 1)[1])
        router = fleet.router_pid
        assert router is not None, "the supervisor should have started its own router"
        listening: dict[int, list[tuple[str, int]]] = {}
        for pid in fleet.all_pids():
            for conn in psutil.Process(pid).net_connections(kind="inet"):
                assert conn.type == socket.SOCK_STREAM, f"pid {pid}: a non-TCP socket {conn}"
                assert conn.laddr.ip == "127.0.0.1", f"pid {pid}: socket off loopback {conn}"
                if conn.status == psutil.CONN_LISTEN:
                    listening.setdefault(pid, []).append((conn.laddr.ip, conn.laddr.port))
                else:
                    assert conn.raddr and conn.raddr.ip == "127.0.0.1", conn
        assert listening == {router: [("127.0.0.1", port)]}


# --------------------------------------------------- user/password and ACL


@pytest.fixture(scope="module")
def secured(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """A fleet with user/password login and access control: sim/** and params/*/set only
    for the trusted user ``operator`` (and the fleet's own ``grabber``)."""
    folder = tmp_path_factory.mktemp("secured")
    passwords = write_users(folder, "grabber", "operator", "guest")
    path = folder / "sec.toml"
    path.write_text(
        'name = "sec"\nrobot = "ur10"\n'
        + LIGHT_SERVICES
        + """
[services.executor]
module = "services.executor"
args = ["--rate", "max"]
ready_timeout = 60.0

[security]
users_file = "users.txt"
user = "grabber"
password_file = "grabber.pw"

[security.access]
trusted = [{ users = ["operator"] }]
restricted = ["sim/**", "params/*/set"]
"""
    )
    with Fleet(str(path)) as fleet:
        yield fleet, passwords, folder


def test_a_client_without_credentials_is_refused_with_a_clear_error(secured: Any) -> None:
    fleet, _, _ = secured
    for extra, who in (({}, "no user/password"), (login("operator", "wrong"), "user 'operator'")):
        start = time.monotonic()
        with pytest.raises(AccessDeniedError) as info:
            open_client([fleet.endpoint], extra).close()
        took = time.monotonic() - start
        message = str(info.value)
        assert fleet.endpoint in message and "refused the connection" in message, message
        assert "credentials may be missing or wrong" in message and who in message, message
        assert isinstance(info.value, NoRouterError)
        assert took < 2.0, f"refusal took {took:.3f} s"
    # A port where nothing listens is still "no router", not "refused".
    with pytest.raises(NoRouterError) as nothing:
        open_client([f"tcp/127.0.0.1:{free_port()}"]).close()
    assert not isinstance(nothing.value, AccessDeniedError)


def test_secrets_stay_in_private_files(secured: Any) -> None:
    """Passwords reach the router and the services through mode-600 files, never argv."""
    fleet, passwords, _ = secured
    for name in ("zenoh-router.json5", "zenoh-client.json5"):
        path = fleet.run_dir() / name
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, path
        assert passwords["grabber"] in path.read_text()
    for pid in fleet.all_pids():
        cmdline = " ".join(psutil.Process(pid).cmdline())
        assert not any(p in cmdline for p in passwords.values()), cmdline


def test_a_supervisor_without_the_credentials_says_so(secured: Any, tmp_path: Path) -> None:
    fleet, _, _ = secured
    path = tmp_path / "plain.toml"
    path.write_text('name = "plain"\nrobot = "ur10"\n' + LIGHT_SERVICES)
    env = {**os.environ, "GRABBER_RUN_DIR": str(tmp_path / "runs")}
    env.pop("GRABBER_ZENOH_CONFIG", None)
    done = subprocess.run(
        [*CLI, "up", str(path), "--connect", fleet.endpoint],
        env=env, capture_output=True, text=True, timeout=60, cwd=ROOT,
    )  # fmt: skip
    assert done.returncode == 1, done
    assert "cannot use the router" in done.stderr and "refused the connection" in done.stderr


def test_the_cli_says_the_router_refused_it(secured: Any) -> None:
    fleet, _, _ = secured
    done = cli("param", "get", "sec", "gripper_id", "--connect", fleet.endpoint)
    assert done.returncode == 3, done
    assert "refused the connection" in done.stderr and fleet.endpoint in done.stderr, done.stderr
    assert "Traceback" not in done.stderr


def test_a_trusted_user_reaches_every_service(secured: Any) -> None:
    fleet, passwords, _ = secured
    with open_client([fleet.endpoint], login("operator", passwords["operator"])) as s:
        assert call(s, "grabber/sec/params/gripper_id") == [
            ("grabber/sec/params/gripper_id", {"name": "gripper_id", "value": 1})
        ]
        # the set reaches the store (which refuses it: gripper_id is read-only while running)
        with pytest.raises(AssertionError, match="read_only_param"):
            call(s, "grabber/sec/params/gripper_id/set", {"value": 1})
        assert "toy_block" in SimClient(s, "sec").list_models()
        hw = call(s, "grabber/sec/hw/vacuum", {"enable": False})  # hardware: trusted only
        assert hw and hw[0][1]["enabled"] is False


def test_access_control_limits_an_untrusted_user(secured: Any) -> None:
    fleet, passwords, _ = secured
    with (
        open_client([fleet.endpoint], login("operator", passwords["operator"])) as op,
        open_client([fleet.endpoint], login("guest", passwords["guest"])) as guest,
    ):
        sim = SimClient(op, "sec")
        block = sim.get_model_state("toy_block")
        moved = msgspec.structs.replace(
            block, position=msgspec.structs.replace(block.position, x=block.position.x + 0.05)
        )
        sim.set_model_state("toy_block", moved)
        # Allowed: reading parameters, frames; seeing the services' liveliness tokens.
        assert call(guest, "grabber/sec/params/gripper_id")[0][1]["value"] == 1
        assert call(guest, "grabber/sec/frames", {"target_frame": "world", "source_frame": "world"})
        tokens = {str(r.ok.key_expr) for r in guest.liveliness().get("grabber/sec/**") if r.ok}
        assert {"grabber/sec/params", "grabber/sec/executor"} <= tokens
        # Denied: comes back empty, exactly like "no such service".
        with pytest.raises(NoServiceError, match="access control"):
            ServiceClient(guest, "grabber/sec/sim/list_models", timeout=2.0).call({})
        assert call(guest, "grabber/sec/params/gripper_id/set", {"value": 4}) == []
        # Denied by default: what moves the hardware directly, and cancelling goals.
        assert call(guest, "grabber/sec/hw/vacuum", {"enable": True}) == []
        for action in ("object_grabber", "cart_move", "follow_joint_trajectory"):
            assert call(guest, f"grabber/sec/{action}/_action/cancel_goal", {"goal_id": ""}) == []
        assert call(guest, "grabber/sec/follow_joint_trajectory/_action/send_goal", {}) == []
        # Wildcards leak nothing and do not even reach the restricted services: sim/reset
        # would put the block back; a wildcard set would change the parameter.
        for key in ("grabber/sec/**", "grabber/**", "**", "grabber/sec/sim/*", "grabber/*/sim/**"):
            assert call(guest, key, {}) == [], key
        assert call(guest, "grabber/sec/params/**", {"value": 4}) == []
        after = sim.get_model_state("toy_block")
        assert after.position.x == pytest.approx(moved.position.x, abs=1e-6), "sim/reset ran"
        assert call(op, "grabber/sec/params/gripper_id")[0][1]["value"] == 1
        # An untrusted client cannot pose as a service: its token and queryable stay unseen.
        token = guest.liveliness().declare_token("grabber/sec/cart_move")
        fake = guest.declare_queryable("grabber/sec/fake", lambda q: q.reply(q.key_expr, b"x"))
        time.sleep(0.3)
        assert not [r for r in op.liveliness().get("grabber/sec/cart_move", timeout=1) if r.ok]
        assert call(op, "grabber/sec/fake") == []
        token.undeclare()
        fake.undeclare()
        sim.set_model_state("toy_block", block)


def test_the_cli_says_a_denied_call_got_no_answer(secured: Any, tmp_path: Path) -> None:
    fleet, _, folder = secured
    config = tmp_path / "guest.json5"
    made = subprocess.run(
        [sys.executable, "-m", "compose.security", "client-config", str(folder / "sec.toml"),
         "--user", "guest", "--password-file", str(folder / "guest.pw"), "-o", str(config)],
        capture_output=True, text=True, timeout=30, cwd=ROOT,
    )  # fmt: skip
    assert made.returncode == 0, made.stderr
    assert stat.S_IMODE(config.stat().st_mode) == 0o600
    assert '"guest"' in config.read_text()
    ok = cli("param", "get", "sec", "gripper_id", "--connect", fleet.endpoint, config=config)
    assert ok.returncode == 0, ok.stderr
    denied = cli(
        "service", "call", "grabber/sec/sim/list_models", "{}", "--connect", fleet.endpoint,
        "--timeout", "2", config=config,
    )  # fmt: skip
    assert denied.returncode == 3, denied
    assert "nothing answered" in denied.stderr and "access control" in denied.stderr


# ------------------------------------------------------------------- TLS


def test_tls_needs_the_ca_certificate(tmp_path: Path) -> None:
    """A TLS router (no client certificates): a client needs the CA that signed it."""
    certs = make_certificates(tmp_path, {"router": ["127.0.0.1"]})
    endpoint = f"tls/127.0.0.1:{free_port()}"
    router = open_router(
        [endpoint],
        extra={
            f"{TLS}/listen_certificate": str(certs["router"]),
            f"{TLS}/listen_private_key": str(certs["router"].with_suffix(".key")),
        },
    )
    try:
        with pytest.raises(AccessDeniedError, match="no TLS CA certificate"):
            open_client([endpoint]).close()
        open_client([endpoint], {f"{TLS}/root_ca_certificate": str(certs["ca"])}).close()
    finally:
        router.close()


def test_a_fleet_with_mutual_tls(tmp_path: Path) -> None:
    """The supervisor's router listens with TLS and requires client certificates; its
    services present the host's certificate; a client needs the CA and its own certificate."""
    certs = make_certificates(tmp_path, {"host": ["127.0.0.1"], "alice": []})
    path = tmp_path / "tls.toml"
    path.write_text(
        'name = "tlsf"\nrobot = "ur10"\n'
        + LIGHT_SERVICES
        + '[security]\nca = "ca.pem"\ncertificate = "host.pem"\nkey = "host.key"\nmtls = true\n'
    )
    ca = {f"{TLS}/root_ca_certificate": str(certs["ca"])}
    alice = {
        **ca,
        f"{TLS}/enable_mtls": True,
        f"{TLS}/connect_certificate": str(certs["alice"]),
        f"{TLS}/connect_private_key": str(certs["alice"].with_suffix(".key")),
    }
    with Fleet(str(path), endpoint=f"tls/127.0.0.1:{free_port()}") as fleet:
        with pytest.raises(AccessDeniedError, match="no client certificate"):
            open_client([fleet.endpoint], ca).close()
        with pytest.raises(AccessDeniedError):
            open_client([fleet.endpoint.replace("tls/", "tcp/")], alice).close()
        with open_client([fleet.endpoint], alice) as s:
            assert call(s, "grabber/tlsf/params/gripper_id")[0][1]["value"] == 1


# --------------------------------------------------- configuration errors


def _spec(tmp_path: Path, security: str) -> Any:
    path = tmp_path / "f.toml"
    path.write_text('name = "f"\nrobot = "ur10"\n' + LIGHT_SERVICES + security)
    return load_fleet(str(path))


def test_security_settings_that_cannot_work_are_refused(tmp_path: Path) -> None:
    with pytest.raises(FleetError, match="go together"):
        _spec(tmp_path, '[security]\nuser = "grabber"\n')
    with pytest.raises(FleetError, match="mtls needs ca"):
        _spec(tmp_path, "[security]\nmtls = true\n")
    spec = _spec(tmp_path, '[security]\nca = "missing.pem"\n')
    with pytest.raises(SecurityConfigError, match="no such file"):
        router_settings(spec)
    with pytest.raises(SecurityConfigError, match="nobody is trusted"):
        access_control(AccessSpec(restricted=["sim/**"]), "f")
    with pytest.raises(SecurityConfigError, match="covers only part"):
        allowed_calls(AccessSpec(restricted=["params/gripper_id/set"]))
    no_tls = Supervisor(_spec(tmp_path, ""), tmp_path / "runs", endpoints=["tls/127.0.0.1:1"])
    with pytest.raises(SupervisorError, match=r"security\.ca is not set"):
        no_tls.run()


def test_access_control_compiles_to_default_deny() -> None:
    acl = access_control(
        AccessSpec(trusted=[SubjectSpec(interfaces=["lo"])], restricted=["sim/**"]), "f", "me"
    )
    assert acl["default_permission"] == "deny"
    calls = next(r for r in acl["rules"] if r["id"] == "calls")
    assert "grabber/f/sim/reset" not in calls["key_exprs"]
    assert "grabber/f/manip_query" in calls["key_exprs"]
    assert calls["flows"] == ["ingress"] and calls["messages"] == ["query"]
    assert acl["subjects"][:2] == [
        {"id": "trusted-0", "interfaces": ["lo"]},
        {"id": "trusted-1", "usernames": ["me"]},
    ]
    # by default, untrusted clients may not move the hardware directly nor cancel goals
    default = allowed_calls(AccessSpec())
    for call in ("follow_joint_trajectory/_action/send_goal", "hw/vacuum", "hw/fingers"):
        assert call in STANDARD_CALLS and call not in default
    assert not [c for c in default if c.endswith("cancel_goal")]
    assert "object_grabber/_action/send_goal" in default and "hw/state" in default
    everything = AccessSpec(calls=list(STANDARD_CALLS))  # a file's own calls: taken as given
    assert allowed_calls(everything) == list(STANDARD_CALLS)

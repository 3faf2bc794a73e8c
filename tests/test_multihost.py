"""A fleet split over two hosts, each with its own router, the routers linked: two network
namespaces made by the test (a veth pair, addresses 10.213.X.1 / .2 inside them only).

Host ``arm`` runs the executor and the gripper, host ``brain`` the rest; each host's supervisor
starts only its part (the host is found from its address) and waits for the dependencies on
the other host by their liveliness tokens. The example client's pick-and-place runs from
``brain`` over plain TCP, then over mutual TLS with user/password logins and access control.
Needs root and iproute2 (``.ci/run`` installs it); skipped with the reason otherwise.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from tls_certs import make_certificates

from compose.fleet import FleetError, load_fleet
from compose.hosts import choose_host
from compose.testing import Fleet, wait_all_ready

ROOT = Path(__file__).resolve().parent.parent
PORT = 17447  # inside namespaces of our own: nothing else listens there
HOSTS = {"executor": "arm", "gripper": "arm"}  # every other service runs on "brain"

#: Run inside a namespace: the block's final pose and the query round trips to the executor.
PROBE = r"""
import json, math, statistics, sys, time
from objectgrabber.bus.errors import NoServiceError
from objectgrabber.bus.session import open_client
from objectgrabber.sdk import SimClient
endpoint, fleet, check_block = sys.argv[1], sys.argv[2], sys.argv[3] == "1"
out = {}
with open_client([endpoint]) as s:
    key = f"grabber/{fleet}/hw/state"
    times = []
    for _ in range(60):
        t = time.perf_counter()
        replies = [r for r in s.get(key, payload=b"{}", timeout=5) if r.ok is not None]
        times.append(time.perf_counter() - t)
        assert replies, f"no reply on {key}"
    out["round_trip_ms"] = statistics.median(times[10:]) * 1000
    tokens = s.liveliness().get(f"grabber/{fleet}/**", timeout=5)
    out["tokens"] = sum(1 for r in tokens if r.ok is not None)
    try:
        pose = SimClient(s, fleet, timeout=3).get_model_state("toy_block")
        p, q = pose.position, pose.orientation
        yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
        out["block"] = [p.x, p.y, p.z, yaw]
    except NoServiceError as exc:
        out["sim_denied"] = str(exc)
print(json.dumps(out))
"""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20, check=check)


@dataclass
class Hosts:
    """Two network namespaces linked by a veth pair."""

    arm: str
    brain: str
    arm_ip: str
    brain_ip: str

    def run(self, ns: str) -> list[str]:
        """The prefix that runs a command in namespace ``ns``."""
        return ["ip", "netns", "exec", ns]


@pytest.fixture(scope="module")
def hosts() -> Iterator[Hosts]:
    """Namespaces ``og<tag>a`` / ``og<tag>b`` (unique per run), removed even on failure."""
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root (ip netns add)")
    if shutil.which("ip") is None:
        pytest.skip("no `ip` command (Debian package iproute2)")
    tag = f"{os.getpid() % 10000}{secrets.token_hex(2)}"
    subnet = f"10.213.{secrets.randbelow(254) + 1}"
    made = Hosts(f"og{tag}a", f"og{tag}b", f"{subnet}.1", f"{subnet}.2")
    created: list[str] = []
    try:
        for ns in (made.arm, made.brain):
            done = _ip("netns", "add", ns, check=False)
            if done.returncode != 0:
                pytest.skip(f"cannot create a network namespace: {done.stderr.strip()}")
            created.append(ns)
        va, vb = f"og{tag}va", f"og{tag}vb"
        _ip("link", "add", va, "type", "veth", "peer", "name", vb)
        _ip("link", "set", va, "netns", made.arm)
        _ip("link", "set", vb, "netns", made.brain)
        for ns, dev, addr in ((made.arm, va, made.arm_ip), (made.brain, vb, made.brain_ip)):
            _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield made
    finally:
        failures = [
            f"{ns}: {done.stderr.strip()}"
            for ns in created
            if (done := _ip("netns", "del", ns, check=False)).returncode != 0
        ]
        if failures:
            raise RuntimeError("could not remove network namespaces: " + "; ".join(failures))


def write_fleet(folder: Path, hosts: Hosts, scheme: str, security: str = "") -> Path:
    """compose/ur10.toml with ``[hosts]``, a host per service and ``security``."""
    text = (ROOT / "compose" / "ur10.toml").read_text()
    text = re.sub(
        r"^\[services\.(\w+)\]$",
        lambda m: f'{m.group(0)}\nhost = "{HOSTS.get(m.group(1), "brain")}"',
        text,
        flags=re.M,
    )
    cert = {name: f'certificate = "{name}.pem"\nkey = "{name}.key"\n' for name in ("arm", "brain")}
    tls = scheme == "tls"
    text += (
        f'\n[hosts.arm]\nendpoint = "{scheme}/{hosts.arm_ip}:{PORT}"\n'
        + (cert["arm"] if tls else "")
        + f'\n[hosts.brain]\nendpoint = "{scheme}/{hosts.brain_ip}:{PORT}"\n'
        + (cert["brain"] if tls else "")
        + security
    )
    path = folder / f"cell-{scheme}.toml"
    path.write_text(text)
    return path


def host_fleet(path: Path, hosts: Hosts, host: str, endpoint: str, tmp: Path) -> Fleet:
    return Fleet(
        str(path),
        name="cell",
        endpoint=endpoint,
        overrides={"executor.rate": "max"},
        run_dir=tmp / f"runs-{host}",
        wrapper=hosts.run(hosts.arm if host == "arm" else hosts.brain),
        ready_timeout=90.0,
    )


def in_namespace(
    hosts: Hosts, ns: str, argv: list[str], config: Path | None = None, timeout: float = 90.0
) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRABBER_")}
    if config is not None:
        env["GRABBER_ZENOH_CONFIG"] = str(config)
    return subprocess.run(
        [*hosts.run(ns), *argv], env=env, capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


def probe(
    hosts: Hosts, ns: str, endpoint: str, config: Path | None, block: bool, fleet: str = "cell"
) -> Any:
    done = in_namespace(
        hosts,
        ns,
        [sys.executable, "-c", PROBE, endpoint, fleet, "1" if block else "0"],
        config,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def run_cell(path: Path, hosts: Hosts, scheme: str, tmp: Path, client_config: Path | None) -> Any:
    """Start both parts, run the example client from brain, probe from both hosts."""
    arm_ep, brain_ep = f"{scheme}/{hosts.arm_ip}:{PORT}", f"{scheme}/{hosts.brain_ip}:{PORT}"
    # arm's supervisor gets the file's router endpoint, as `grabber up` without --connect
    # does: with [hosts] it must listen on its host's endpoint instead.
    arm = host_fleet(path, hosts, "arm", load_fleet(str(path)).router.endpoint, tmp)
    brain = host_fleet(path, hosts, "brain", brain_ep, tmp)
    with ExitStack() as stack:
        for fleet in (brain, arm):  # brain first: its cart_move waits for arm's executor
            stack.callback(fleet.stop)
            fleet.launch()
        wait_all_ready(arm, brain)
        assert set(arm.pids()) == {"executor", "gripper"}
        assert set(brain.pids()) == {
            "params",
            "frames",
            "manip_query",
            "cart_move",
            "object_grabber",
            "object_finder",
            "coordinator",
        }
        assert "host brain (elsewhere: executor on arm, gripper on arm)" in brain.log("supervisor")
        assert f"endpoint {arm_ep}; host arm" in arm.log("supervisor")
        client = in_namespace(
            hosts,
            hosts.brain,
            [sys.executable, "examples/object_grabber_client.py", "--fleet", "cell",
             "--connect", brain_ep, "--quiet"],
            client_config,
        )  # fmt: skip
        assert client.returncode == 0, client.stdout + client.stderr
        assert "ok: dropped off object 1000" in client.stdout, client.stdout
        trusted = arm.run_dir() / "zenoh-client.json5"  # the fleet's own credentials
        far = probe(hosts, hosts.brain, brain_ep, trusted if client_config else None, True)
        near = probe(hosts, hosts.arm, arm_ep, trusted if client_config else None, False)
        as_client = (
            probe(hosts, hosts.brain, brain_ep, client_config, False) if client_config else {}
        )
    x, y, _, yaw = far["block"]
    assert abs(x - 0.5) < 0.02 and abs(y + 0.35) < 0.02, far
    assert abs(abs(yaw) - 3.1416) < 0.1, f"block yaw {yaw} (placed at pi)"
    print(
        f"\n{scheme}: executor round trip {far['round_trip_ms']:.2f} ms through both routers, "
        f"{near['round_trip_ms']:.2f} ms through one"
    )
    return as_client


def test_a_host_runs_its_part_and_waits_for_the_other_hosts_services(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("GRABBER_HOST", raising=False)
    spec = load_fleet(str(write_fleet(tmp_path, Hosts("a", "b", "10.0.0.1", "10.0.0.2"), "tcp")))
    arm, brain = spec.part("arm"), spec.part("brain")
    assert arm.start_order() == ["executor", "gripper"]
    assert brain.start_order() == [
        "params",
        "frames",
        "manip_query",
        "cart_move",
        "object_grabber",
        "object_finder",
        "coordinator",
    ]
    assert arm.remote["params"] == "brain" and brain.remote["executor"] == "arm"
    assert arm.router.endpoint == f"tcp/10.0.0.1:{PORT}" and arm.router.peers == []
    assert brain.router.peers == [f"tcp/10.0.0.1:{PORT}"]  # the later host links to the earlier
    assert choose_host(spec, "brain") == "brain"
    with pytest.raises(FleetError, match="which host is this"):
        choose_host(spec)  # neither 10.0.0.1 nor 10.0.0.2 is on this machine
    with pytest.raises(FleetError, match="unknown host"):
        spec.part("nowhere")


@pytest.mark.slow
def test_pick_and_place_across_two_hosts(hosts: Hosts, tmp_path: Path) -> None:
    path = write_fleet(tmp_path, hosts, "tcp")
    run_cell(path, hosts, "tcp", tmp_path, None)


@pytest.mark.slow
def test_pick_and_place_across_two_hosts_with_mutual_tls_and_logins(
    hosts: Hosts, tmp_path: Path
) -> None:
    certs = make_certificates(
        tmp_path, {"arm": [hosts.arm_ip], "brain": [hosts.brain_ip], "operator": []}
    )
    users = {"grabber": secrets.token_urlsafe(12), "operator": secrets.token_urlsafe(12)}
    (tmp_path / "users.txt").write_text("".join(f"{u}:{p}\n" for u, p in users.items()))
    for user, password in users.items():
        (tmp_path / f"{user}.pw").write_text(password + "\n")
    security = """
[security]
users_file = "users.txt"
user = "grabber"
password_file = "grabber.pw"
ca = "ca.pem"
mtls = true

[security.access]
trusted = [{ cert_common_names = ["arm", "brain"] }]
restricted = ["sim/**", "params/*/set"]
"""
    path = write_fleet(tmp_path, hosts, "tls", security)
    config = tmp_path / "operator.json5"
    made = subprocess.run(
        [sys.executable, "-m", "compose.security", "client-config", str(path), "--user",
         "operator", "--password-file", str(tmp_path / "operator.pw"), "--certificate",
         str(certs["operator"]), "--key", str(certs["operator"].with_suffix(".key")),
         "-o", str(config)],
        capture_output=True, text=True, timeout=30, cwd=ROOT,
    )  # fmt: skip
    assert made.returncode == 0, made.stderr
    as_operator = run_cell(path, hosts, "tls", tmp_path, config)
    assert "access control" in as_operator["sim_denied"]


EXAMPLE = ROOT / "compose" / "examples" / "two_machines"


def example_cell(folder: Path, hosts: Hosts, n: int) -> Path:
    """compose/examples/two_machines/cell<n>.toml with machine m1 on ``arm``, m2 on ``brain``."""
    text = (EXAMPLE / f"cell{n}.toml").read_text()
    text = text.replace("10.0.0.1", hosts.arm_ip).replace("10.0.0.2", hosts.brain_ip)
    path = folder / f"cell{n}.toml"
    path.write_text(text)
    return path


def link_bytes(hosts: Hosts) -> int:
    """Bytes sent and received so far on ``arm``'s end of the link between the namespaces."""
    done = _ip("-n", hosts.arm, "-s", "-j", "link", "show")
    return sum(
        link["stats64"]["rx"]["bytes"] + link["stats64"]["tx"]["bytes"]
        for link in json.loads(done.stdout)
        if link["ifname"] != "lo"
    )


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_cells_of_the_two_machine_example_run_tasks_sent_from_the_other_machine(
    hosts: Hosts, tmp_path: Path
) -> None:
    """Cell 1 on machine m1 (``arm``), cell 3 on m2 (``brain``), each machine's router its first
    cell's; each cell's task is sent from the other machine, across the linked routers."""
    m1_ep, m2_ep = f"tcp/{hosts.arm_ip}:7447", f"tcp/{hosts.brain_ip}:7447"
    cells = {
        n: Fleet(
            str(example_cell(tmp_path, hosts, n)),
            endpoint=ep,
            overrides={"executor.rate": "max"},
            run_dir=tmp_path / f"runs-{n}",
            wrapper=hosts.run(ns),
            ready_timeout=150.0,
        )
        for n, ep, ns in ((1, m1_ep, hosts.arm), (3, m2_ep, hosts.brain))
    }
    with ExitStack() as stack:
        for fleet in cells.values():
            stack.callback(fleet.stop)
            fleet.launch()
        wait_all_ready(*cells.values())
        # each machine's router started by its (first) cell; m2's linked to m1's
        assert cells[1].router_pid is not None and cells[3].router_pid is not None
        idle_from, idle_start = link_bytes(hosts), time.monotonic()
        time.sleep(3.0)  # a measuring interval, not a wait for anything
        idle = (link_bytes(hosts) - idle_from) / (time.monotonic() - idle_start)
        env = {k: v for k, v in os.environ.items() if not k.startswith("GRABBER_")}
        clients = {
            n: subprocess.Popen(
                [
                    *hosts.run(ns),
                    sys.executable,
                    "examples/object_grabber_client.py",
                    "--fleet",
                    f"cell{n}",
                    "--connect",
                    ep,
                    "--quiet",
                ],
                env=env,
                cwd=ROOT,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
            for n, ep, ns in ((1, m2_ep, hosts.brain), (3, m1_ep, hosts.arm))
        }
        for client in clients.values():
            stack.callback(client.kill)  # only if it is still running after its bounded wait
        busy_from, busy_start = link_bytes(hosts), time.monotonic()
        outputs = {n: c.communicate(timeout=180)[0] for n, c in clients.items()}
        busy = (link_bytes(hosts) - busy_from) / (time.monotonic() - busy_start)
        for n, client in clients.items():
            assert client.returncode == 0, outputs[n]
            assert "ok: dropped off object 1000" in outputs[n], outputs[n]
        far = {
            n: probe(hosts, ns, ep, None, True, f"cell{n}")
            for n, ep, ns in ((1, m2_ep, hosts.brain), (3, m1_ep, hosts.arm))
        }
        near = probe(hosts, hosts.arm, m1_ep, None, False, "cell1")
    for n, seen in far.items():
        x, y, _, yaw = seen["block"]
        assert abs(x - 0.5) < 0.02 and abs(y + 0.35) < 0.02, (n, seen)
        assert abs(abs(yaw) - 3.1416) < 0.1, f"cell{n}: block yaw {yaw} (placed at pi)"
    print(
        f"\ntwo machines, a cell each: link {idle / 1e3:.2f} kB/s idle, {busy / 1e3:.1f} kB/s "
        f"while each machine drives the other's cell; executor round trip "
        f"{far[1]['round_trip_ms']:.2f} ms from the other machine, {near['round_trip_ms']:.2f} "
        f"ms on its own; {far[1]['tokens']} liveliness tokens of cell1 seen from m2"
    )

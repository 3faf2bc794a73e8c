"""Process level: the params and frames services on a real router, through the SDK's client,
the CLI and a plain Zenoh ``get`` with no project code; every bad input gets a structured error
and the service keeps serving."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import msgspec
import pytest
from conftest import ROOT, Bus, run_cli

from objectgrabber.bus import codec
from objectgrabber.bus.errors import NoServiceError, ServiceError
from objectgrabber.bus.service import Service, ServiceClient

FRAMES = "grabber/ur10/frames"


@pytest.fixture(scope="module")
def fleet(module_bus: Bus) -> Iterator[Bus]:
    module_bus.service("services.params")
    module_bus.service("services.frames")
    module_bus.service("services.frames", "baxter")
    yield module_bus


def raw_get(bus: Bus, key: str, payload: bytes | None, encoding: str | None) -> list[Any]:
    """Replies as (ok?, encoding, bytes)."""
    kwargs: dict[str, Any] = {"timeout": 5.0}
    if payload is not None:
        kwargs["payload"] = payload
    if encoding is not None:
        kwargs["encoding"] = encoding
    out = []
    for reply in bus.session.get(key, **kwargs):
        sample = reply.ok if reply.ok is not None else reply.err
        out.append((reply.ok is not None, str(sample.encoding), sample.payload.to_bytes()))
    return out


REQ = {"target_frame": "world", "source_frame": "system_ref_frame"}


@pytest.mark.parametrize(
    ("encoding", "encode"),
    [
        ("application/json", msgspec.json.encode),
        ("application/msgpack", msgspec.msgpack.encode),
        (None, msgspec.json.encode),
        ("text/plain", msgspec.json.encode),
    ],
)
def test_frames_answers_in_the_request_encoding(
    fleet: Bus, encoding: str | None, encode: Callable[[Any], bytes]
) -> None:
    [(ok, enc, data)] = raw_get(fleet, FRAMES, encode(REQ), encoding)
    assert ok
    if encoding == "application/msgpack":
        assert enc.startswith("application/msgpack")
        reply = msgspec.msgpack.decode(data)
    else:
        assert enc.startswith("application/json")
        reply = json.loads(data)
    assert reply["header"]["frame_id"] == "world"
    assert reply["child_frame_id"] == "system_ref_frame"
    assert reply["transform"]["translation"] == {"x": 0.0, "y": 0.0, "z": 0.0}


def test_frames_chains_through_the_tree(fleet: Bus) -> None:
    client = ServiceClient[Any](fleet.session, "grabber/baxter/frames")
    reply = client.call({"target_frame": "torso", "source_frame": "system_ref_frame"})
    assert reply["transform"]["translation"]["z"] == pytest.approx(-0.91)
    reply = client.call({"target_frame": "world", "source_frame": "torso"})
    assert reply["transform"]["translation"]["z"] == pytest.approx(0.91)
    ur10 = ServiceClient[Any](fleet.session, FRAMES)
    reply = ur10.call({"target_frame": "base_link", "source_frame": "system_ref_frame"})
    assert reply["transform"]["translation"]["z"] == pytest.approx(-0.852)


def test_unknown_frame_names_the_known_ones(fleet: Bus) -> None:
    client = ServiceClient[Any](fleet.session, FRAMES)
    with pytest.raises(ServiceError) as err:
        client.call({"target_frame": "nowhere", "source_frame": "world"})
    assert err.value.code == "unknown_frame"
    assert "nowhere" in err.value.message and "system_ref_frame" in err.value.message


def test_moving_frames_are_not_connected(fleet: Bus) -> None:
    client = ServiceClient[Any](fleet.session, FRAMES)
    with pytest.raises(ServiceError) as err:
        client.call({"target_frame": "world", "source_frame": "generic_gripper_frame"})
    assert err.value.code == "not_connected"
    reply = client.call({"target_frame": "tool0", "source_frame": "generic_gripper_frame"})
    assert reply["transform"]["translation"]["z"] == pytest.approx(0.02)


def test_params_read_and_set(fleet: Bus) -> None:
    get = ServiceClient[Any](fleet.session, "grabber/ur10/params/gripper_id")
    assert get.call(None) == {"name": "gripper_id", "value": 1}
    [(ok, enc, data)] = raw_get(fleet, "grabber/ur10/params/gripper_id", None, None)
    assert ok and enc.startswith("application/json") and json.loads(data)["value"] == 1
    setter = ServiceClient[Any](fleet.session, "grabber/ur10/params/gripper_id/set")
    for value in (5, 99, -1, 2**63 - 1):  # read at start-up: never changed while running
        with pytest.raises(ServiceError) as err:
            setter.call({"value": value})
        assert err.value.code == "read_only_param" and "restart" in err.value.message
    assert get.call(None)["value"] == 1
    with pytest.raises(ServiceError) as err:
        ServiceClient[Any](fleet.session, "grabber/ur10/params/nope").call(None)
    assert err.value.code == "unknown_param" and "gripper_id" in err.value.message


def _nested(depth: int) -> bytes:
    return b'{"target_frame": ' + b"[" * depth + b"]" * depth + b', "source_frame": "world"}'


BAD_INPUTS = {
    "not_json": (b"this is not json", "application/json"),
    "not_msgpack": (b"\xc1\xc1\xc1", "application/msgpack"),
    "msgpack_sent_as_json": (msgspec.msgpack.encode(REQ), None),
    "wrong_types": (b'{"target_frame": 3, "source_frame": "world"}', "application/json"),
    "missing_field": (b'{"target_frame": "world"}', "application/json"),
    "unknown_field": (b'{"target_frame": "world", "source_frame": "a", "x": 1}', None),
    "array_not_object": (b"[1, 2, 3]", "application/json"),
    "huge": (b'{"target_frame": "' + b"a" * (10 << 20) + b'", "source_frame": "w"}', None),
    "deeply_nested": (_nested(100_000), "application/json"),
    "unsupported_encoding": (b"<xml/>", "application/xml"),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_gets_a_structured_error_and_the_service_keeps_serving(
    fleet: Bus, case: str
) -> None:
    payload, encoding = BAD_INPUTS[case]
    replies = raw_get(fleet, FRAMES, payload, encoding)
    assert len(replies) == 1, replies
    ok, enc, data = replies[0]
    assert not ok
    fmt = codec.format_of(enc)
    err = codec.decode(data, dict[str, str], fmt)
    assert err["code"] == "invalid_request", err
    assert err["message"]
    # still serving
    assert ServiceClient[Any](fleet.session, FRAMES).call(REQ)["child_frame_id"] == (
        "system_ref_frame"
    )


def test_nan_in_msgpack_is_rejected(fleet: Bus) -> None:
    replies = raw_get(
        fleet,
        "grabber/ur10/params/gripper_id/set",
        msgspec.msgpack.encode({"value": float("nan")}),
        "application/msgpack",
    )
    # a NaN parameter value is a float where an int is held: refused
    assert not replies[0][0]


def test_no_service_is_reported(fleet: Bus) -> None:
    with pytest.raises(NoServiceError):
        ServiceClient[Any](fleet.session, "grabber/ur10/nothing_here", timeout=1.0).call({})


def test_cli_param_and_service_call(fleet: Bus) -> None:
    out = run_cli(fleet, "param", "get", "ur10", "gripper_id")
    assert out.returncode == 0 and out.stdout.strip() == "1", out.stderr
    out = run_cli(fleet, "service", "call", FRAMES, json.dumps(REQ), "--json")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["child_frame_id"] == "system_ref_frame"
    out = run_cli(fleet, "service", "call", "frames", json.dumps(REQ), "--fleet", "baxter")
    assert out.returncode == 0, out.stderr
    out = run_cli(
        fleet, "service", "call", FRAMES, '{"target_frame": "nowhere", "source_frame": "world"}'
    )
    assert out.returncode == 1 and "unknown_frame" in out.stderr
    out = run_cli(fleet, "service", "call", FRAMES, "{not json")
    assert out.returncode == 2
    out = run_cli(fleet, "service", "call", "grabber/ur10/nothing", "{}", "--timeout", "1")
    assert out.returncode == 3 and "nothing answered" in out.stderr
    out = run_cli(fleet, "list", "ur10", "--json")
    assert out.returncode == 0
    assert json.loads(out.stdout)["ur10"] == {"frames": "ready", "params": "ready"}
    out = run_cli(fleet, "interface", "show", "ManipQueryRequest")
    assert out.returncode == 0 and "grasp_option" in out.stdout
    out = run_cli(fleet, "interface", "show", "Nope")
    assert out.returncode == 2


def test_cli_without_router_says_which_endpoint(fleet: Bus) -> None:
    out = run_cli(fleet, "list", "--connect", "tcp/127.0.0.1:9")
    assert out.returncode == 3 and "tcp/127.0.0.1:9" in out.stderr


def test_plain_zenoh_client(fleet: Bus) -> None:
    """A client with no project code: zenoh + json only, as any Zenoh tool would query."""
    script = textwrap.dedent(f"""
        import json, zenoh
        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", '["{fleet.endpoint}"]')
        conf.insert_json5("scouting/multicast/enabled", "false")
        with zenoh.open(conf) as s:
            out = {{}}
            for r in s.get("grabber/ur10/params/gripper_id", timeout=5):
                out["param"] = json.loads(r.ok.payload.to_bytes())
            req = json.dumps({{"target_frame": "world", "source_frame": "system_ref_frame"}})
            for r in s.get("grabber/ur10/frames", payload=req, timeout=5):
                out["frames"] = json.loads(r.ok.payload.to_bytes())
            for r in s.get("grabber/ur10/frames", payload='{{"target_frame": "x"}}', timeout=5):
                out["error"] = json.loads(r.err.payload.to_bytes())
            print(json.dumps(out))
    """)
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=30
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["param"] == {"name": "gripper_id", "value": 1}
    assert out["frames"]["child_frame_id"] == "system_ref_frame"
    assert out["error"]["code"] == "invalid_request"


def test_param_store_writes_only_writable_parameters_of_the_same_type() -> None:
    from services.params.__main__ import ParamStore

    store = ParamStore({"gripper_id": 1, "rate": 1.0, "name": "x"}, read_only=["gripper_id"])
    assert store.set("rate", 2) == 2 and store.get("rate") == 2
    assert store.set("name", "y") == "y"
    with pytest.raises(ServiceError) as err:
        store.set("rate", "fast")
    assert err.value.code == "invalid_request"
    with pytest.raises(ServiceError) as err:
        store.set("gripper_id", 4)
    assert err.value.code == "read_only_param"


@pytest.mark.parametrize("value", [99, -1, 2**63 - 1, "one", True])
def test_an_unknown_gripper_id_in_the_fleet_file_is_refused(value: Any) -> None:
    from compose.fleet import FleetError
    from services.params.__main__ import check_gripper_id

    with pytest.raises(FleetError, match="not a known gripper; known: 1 "):
        check_gripper_id({"gripper_id": value})
    check_gripper_id({"gripper_id": 4})


def test_a_node_closes_the_zenoh_subscribers_it_was_given(
    fleet: Bus, caplog: pytest.LogCaptureFixture
) -> None:
    """zenoh 1.10's Subscriber has no close(): the node undeclares it, without an error
    (``grabber down`` used to log two AttributeError tracebacks from cart_move)."""
    from objectgrabber.bus.node import Node
    from objectgrabber.bus.session import open_client

    session = open_client([fleet.endpoint])
    node = Node("closing", "ur10", session)
    node.add_closable(session.declare_subscriber("grabber/ur10/joint_states", lambda _s: None))
    with caplog.at_level("ERROR"):
        node.close()
    assert not [r for r in caplog.records if r.levelname == "ERROR"], caplog.text


def test_a_polled_service_answers_on_the_thread_that_serves_its_channel(fleet: Bus) -> None:
    """A polled service answers through its own pump thread, or, with the pump stopped, on
    the thread calling ``serve_pending`` (the pump finishes at most the wait it was in)."""
    threads: list[str] = []

    def handler(request: Any) -> dict[str, Any]:
        threads.append(threading.current_thread().name)
        return {"echo": request["n"]}

    service: Service[Any] = Service(
        fleet.session, "grabber/ur10/test_polled", Any, handler, polled=True, name="polled"
    )
    try:
        client: ServiceClient[Any] = ServiceClient(fleet.session, "grabber/ur10/test_polled")
        assert client.call({"n": 1}, timeout=5.0) == {"echo": 1}
        assert threads == ["pump-polled"]
        service.pump(False)
        pending = [client.request({"n": n}, timeout=10.0) for n in (2, 3, 4)]
        deadline = time.monotonic() + 10.0
        while len(threads) < 4 and time.monotonic() < deadline:
            service.serve_pending()
            time.sleep(0.001)
        assert [p.result() for p in pending] == [{"echo": 2}, {"echo": 3}, {"echo": 4}]
        here = threading.current_thread().name
        assert threads[1:].count(here) >= 2 and set(threads[1:]) <= {here, "pump-polled"}
        service.pump(True)
        assert client.call({"n": 5}, timeout=5.0) == {"echo": 5}
    finally:
        service.close()
    assert service._pump is not None and not service._pump.is_alive()
    service.serve_pending()  # closed: returns at once (a stepping thread may still call it)


def test_shared_memory_only_where_asked() -> None:
    """Zenoh's shared-memory transport costs an idle session ten times the CPU: off in a client
    unless asked (the executor and object_finder ask), on in a router (it forwards the depth
    images the executor sends in it)."""
    from objectgrabber.bus.session import SHARED_MEMORY, client_config, router_config

    def enabled(conf: object) -> bool:
        return bool(json.loads(conf.get_json(SHARED_MEMORY)))  # type: ignore[attr-defined]

    endpoint = ["tcp/127.0.0.1:7447"]
    assert not enabled(client_config(endpoint))
    assert enabled(client_config(endpoint, shared_memory=True))
    assert enabled(router_config(endpoint))
    assert not enabled(router_config(endpoint, shared_memory=False))


@pytest.mark.parametrize("runtime", ["", "garbage"])
def test_a_zenoh_runtime_setting_that_does_not_parse_is_named(runtime: str) -> None:
    """Zenoh panics (a BaseException) at the first session when ``ZENOH_RUNTIME`` does not
    parse: the SDK raises the bus's own error naming the variable, the CLI says it in a line."""
    env = {**os.environ, "ZENOH_RUNTIME": runtime}
    script = textwrap.dedent("""
        from objectgrabber.bus.errors import BusError, ZenohRuntimeError
        from objectgrabber.bus.session import open_client
        try:
            open_client(["tcp/127.0.0.1:9"])
        except ZenohRuntimeError as exc:
            assert isinstance(exc, BusError)
            print("named:", exc)
    """)
    sdk = subprocess.run(
        [sys.executable, "-c", script],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert sdk.returncode == 0, sdk.stderr
    assert sdk.stdout.startswith(f"named: ZENOH_RUNTIME={runtime!r}"), sdk.stdout
    assert "unset it" in sdk.stdout
    cli = subprocess.run(
        [sys.executable, "-m", "objectgrabber.cli.main", "list", "--connect", "tcp/127.0.0.1:9"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert cli.returncode != 0
    last = cli.stderr.strip().splitlines()[-1]
    assert last.startswith(f"grabber: ZENOH_RUNTIME={runtime!r}"), cli.stderr
    assert "Traceback" not in cli.stderr

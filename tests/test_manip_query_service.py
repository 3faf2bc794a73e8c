"""Process level: the manip_query service, through the SDK, the CLI and a plain Zenoh get."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from collections.abc import Iterator

import pytest
from conftest import Bus, run_cli

from objectgrabber.bus.errors import ServiceError
from objectgrabber.sdk.manip_query import ManipQueryClient
from schemas.codes import QueryCode
from schemas.manip_query import ManipQueryRequest


@pytest.fixture(scope="module")
def fleet(module_bus: Bus) -> Iterator[Bus]:
    module_bus.service("services.manip_query")
    yield module_bus


def test_toy_block_vacuum_poses(fleet: Bus) -> None:
    client = ManipQueryClient(fleet.session, "ur10")
    assert client.grasp_strategies(1000, 1) == [0]
    grasps = client.poses(1000, 1, QueryCode.GET_GRASP_POSE_TRANSFORMS)
    approaches = client.poses(1000, 1, QueryCode.GET_APPROACH_POSE_TRANSFORMS)
    assert grasps[0].position.z == pytest.approx(0.0175)
    assert grasps[0].orientation.as_list() == pytest.approx([0, 1, 0, 0])
    assert grasps[1].orientation.as_list() == pytest.approx([1, 0, 0, 0])
    assert len(approaches) == len(grasps)
    # approach: 0.1 m back along the gripper z, i.e. the object is 0.1 m further along +z
    assert approaches[0].position.z == pytest.approx(0.1175)


def test_errors(fleet: Bus) -> None:
    client = ManipQueryClient(fleet.session, "ur10")
    with pytest.raises(ServiceError) as err:
        client.query(ManipQueryRequest(4242, 1, 1))
    assert err.value.code == "unknown_object" and "1000 TOY_BLOCK_ID" in err.value.message
    with pytest.raises(ServiceError) as err:
        client.query(ManipQueryRequest(1000, 77, 1))
    assert err.value.code == "unknown_gripper" and "STICKY_FINGERS" in err.value.message
    with pytest.raises(ServiceError) as err:
        client.query(ManipQueryRequest(1000, 1, 99))
    assert err.value.code == "invalid_request"
    # a passive tool: a well-formed question with no answer
    reply = client.query(ManipQueryRequest(1000, 6, 1))
    assert not reply.valid_reply and reply.grasp_strategy_options == []
    assert client.grasp_strategies(1000, 1) == [0]  # still serving


def test_cli_acceptance_commands(fleet: Bus) -> None:
    out = run_cli(
        fleet,
        "service",
        "call",
        "grabber/ur10/manip_query",
        '{"object_id": 1000, "gripper_id": 1, "query_code": 1}',
        "--json",
    )
    assert out.returncode == 0 and json.loads(out.stdout)["grasp_strategy_options"] == [0]
    out = run_cli(
        fleet,
        "service",
        "call",
        "grabber/ur10/manip_query",
        '{"object_id": 4242, "gripper_id": 1, "query_code": 1}',
    )
    assert out.returncode == 1 and "unknown_object" in out.stderr


def test_plain_zenoh_get_in_json(fleet: Bus) -> None:
    script = textwrap.dedent(f"""
        import json, zenoh
        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", '["{fleet.endpoint}"]')
        conf.insert_json5("scouting/multicast/enabled", "false")
        with zenoh.open(conf) as s:
            q = {{"object_id": 1000, "gripper_id": 4, "query_code": 10, "grasp_option": 0}}
            for r in s.get("grabber/ur10/manip_query", payload=json.dumps(q), timeout=5):
                print(r.ok.payload.to_bytes().decode())
    """)
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=30
    )
    assert proc.returncode == 0, proc.stderr
    reply = json.loads(proc.stdout)
    assert reply["valid_reply"] is True
    first = reply["gripper_pose_options"][0]
    assert first["position"] == {"x": 0.0, "y": 0.0, "z": 0.0}
    assert first["orientation"] == {"x": 0.0, "y": 1.0, "z": 0.0, "w": 0.0}


def test_cli_accepts_names(fleet: Bus) -> None:
    out = run_cli(
        fleet,
        "manip",
        "query",
        "ur10",
        "--object",
        "TOY_BLOCK_ID",
        "--gripper",
        "STICKY_FINGERS",
        "--query",
        "GET_GRASP_POSE_TRANSFORMS",
        "--json",
    )
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["gripper_pose_options"][0]["position"]["z"] == 0.0175
    out = run_cli(fleet, "manip", "query", "ur10", "--object", "NOPE", "--gripper", "1")
    assert out.returncode == 2 and "TOY_BLOCK_ID" in out.stderr

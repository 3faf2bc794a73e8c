"""The CLI as a process, the way a ROS 2 user runs it: the verbs of ``ros2 node|topic|service|
action|param`` and tf2_echo, the rule for naming keys, readable output, pipes, latched state,
and the JSON mirror a plain Zenoh subscriber reads. One shared UR10 fleet for the module."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest
from conftest import ROOT, FleetHandle, run_cli, shared_fleet

from objectgrabber.sdk.arm import ArmMotionCommander

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def fleet() -> FleetHandle:
    return shared_fleet("ur10")


def test_version_and_help_list_every_verb(fleet: FleetHandle) -> None:
    out = run_cli(fleet, "--version")
    assert out.returncode == 0 and out.stdout.startswith("grabber 0.")
    out = run_cli(fleet, "--help")
    for verb in ("node", "topic", "service", "action", "param", "frames", "interface"):
        assert f"    {verb} " in out.stdout, verb
    for group, verbs in {
        "topic": ("echo", "list", "info", "hz", "pub"),
        "service": ("call", "list"),
        "action": ("send-goal", "cancel", "list", "info"),
        "param": ("get", "set", "list", "dump"),
        "node": ("list", "info"),
    }.items():
        text = run_cli(fleet, group, "--help").stdout
        assert all(v in text for v in verbs), (group, text)


def test_graph_comes_from_what_services_declare(fleet: FleetHandle) -> None:
    out = run_cli(fleet, "node", "list", "ur10")
    assert out.returncode == 0, out.stderr
    assert "grabber/ur10/cart_move" in out.stdout.split()
    out = run_cli(fleet, "topic", "list", "ur10", "-t")
    assert "grabber/ur10/joint_states [JointState]" in out.stdout.splitlines(), out.stdout
    out = run_cli(fleet, "topic", "info", "ur10", "joint_states", "--json")
    info = json.loads(out.stdout)
    assert info["providers"] == ["grabber/ur10/executor"]
    assert "grabber/ur10/frames" in info["users"]
    out = run_cli(fleet, "service", "list", "ur10", "-t")
    assert "grabber/ur10/manip_query [ManipQueryRequest]" in out.stdout.splitlines()
    out = run_cli(fleet, "action", "list", "-t")
    assert "grabber/ur10/object_grabber [ObjectGrabberGoal]" in out.stdout.splitlines()


def test_param_list_dump_and_the_fleet_rule(fleet: FleetHandle) -> None:
    out = run_cli(fleet, "param", "dump", "ur10")
    assert out.returncode == 0 and out.stdout.splitlines()[:2] == ["[params]", "gripper_id = 1"]
    out = run_cli(fleet, "param", "dump", "--fleet", "ur10", "--format", "json")
    assert json.loads(out.stdout)["gripper_id"] == 1
    assert run_cli(fleet, "param", "list", "ur10").stdout.split() == ["gripper_id"]
    for words in (["ur10", "gripper_id"], ["gripper_id", "--fleet", "ur10"]):
        out = run_cli(fleet, "param", "get", *words)
        assert out.returncode == 0 and out.stdout.strip() == "1", (words, out.stderr)
    out = run_cli(fleet, "param", "get", "grabber/ur10/params/gripper_id")
    assert out.stdout.strip() == "1"
    out = run_cli(fleet, "param", "get", "gripper_id")
    assert out.returncode == 2 and "gripper_id --fleet FLEET" in out.stderr
    request = '{"target_frame": "world", "source_frame": "system_ref_frame"}'
    out = run_cli(fleet, "service", "call", "ur10", "frames", request)
    assert out.returncode == 0 and '"child_frame_id": "system_ref_frame"' in out.stdout
    out = run_cli(fleet, "service", "call", "ur10", "frames", request, "more")
    assert out.returncode == 2 and "unexpected 'more'" in out.stderr
    out = run_cli(fleet, "sim", "models", "ur10", "extra")
    assert out.returncode == 2 and "grabber sim models" in out.stderr  # its own usage


def test_results_name_their_codes_and_round_floats(fleet: FleetHandle) -> None:
    out = run_cli(fleet, "action", "send-goal", "ur10", "object_grabber", '{"action_code": 77}')
    assert out.returncode == 1
    assert '"return_code_name": "ACTION_CODE_UNKNOWN"' in out.stdout, out.stdout
    out = run_cli(fleet, "manip", "query", "ur10", "--object", "toy_block", "--gripper", "1")
    assert out.returncode == 0, out.stderr
    assert '"grasp_strategy_options_names": [\n    "GRASP_FROM_ABOVE"' in out.stdout
    out = run_cli(fleet, "interface", "show", "ObjectGrabberResult")
    assert "FAILED_CANNOT_REACH 1" in out.stdout and "computed_move_time: number [s]" in out.stdout
    out = run_cli(fleet, "interface", "show", "ObjectGrabberGoal")
    assert "≤ 4.0" in out.stdout and "\\u" not in out.stdout
    assert json.loads(run_cli(fleet, "interface", "show", "Clock", "--json").stdout)["$ref"]


def test_feedback_follows_acceptance_and_pipes_close_quietly(fleet: FleetHandle) -> None:
    out = run_cli(
        fleet, "action", "send-goal", "grabber/ur10/object_grabber", '{"action_code": 1}', "-f"
    )
    lines = out.stdout.splitlines()
    assert out.returncode == 0 and lines[0].startswith("goal accepted: "), out.stdout
    assert any(line.startswith("feedback: ") for line in lines)
    # `grabber topic echo … | head -3`: the reader goes away; no traceback, a prompt end.
    pipeline = subprocess.run(
        f"{sys.executable} -m objectgrabber.cli.main topic echo ur10 joint_states | head -3",
        shell=True,
        env=fleet.env,
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    lines = pipeline.stdout.splitlines()
    assert lines[:2] == ["--- grabber/ur10/joint_states", "{"] and len(lines) == 3
    assert lines[2].startswith('  "stamp": ')
    assert "Traceback" not in pipeline.stderr and "BrokenPipe" not in pipeline.stderr


def test_latched_status_and_keyed_json_echo(fleet: FleetHandle) -> None:
    out = run_cli(
        fleet, "topic", "echo", "ur10", "object_grabber/_action/status", "--count", "1", "--json"
    )
    assert out.returncode == 0, out.stderr
    line = json.loads(out.stdout)
    assert line["key"] == "grabber/ur10/object_grabber/_action/status"
    assert isinstance(line["message"]["status_list"], list)
    out = run_cli(fleet, "action", "info", "ur10", "object_grabber")
    assert "Action servers: 1" in out.stdout and "State: idle" in out.stdout, out.stdout
    out = run_cli(fleet, "topic", "echo", "grabber/ur10/**", "--json", "--count", "3")
    keys = {json.loads(line)["key"] for line in out.stdout.splitlines()}
    assert keys <= {"grabber/ur10/joint_states", "grabber/ur10/clock", "grabber/ur10/hw/state"}


def test_topic_hz_and_pub(fleet: FleetHandle) -> None:
    out = run_cli(fleet, "topic", "hz", "ur10", "clock", "--duration", "2.5", "--json")
    assert out.returncode == 0, out.stderr
    stats = json.loads(out.stdout.splitlines()[-1])
    assert stats["rate"] > 5 and 0 <= stats["min"] <= stats["max"] and stats["std_dev"] >= 0
    echo = subprocess.Popen(
        [
            *(sys.executable, "-m", "objectgrabber.cli.main", "topic", "echo", "ur10"),
            *("cli_test", "--count", "1", "--json", "--duration", "30"),
        ],
        env=fleet.env,
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        for _ in range(20):  # until the echo's subscriber is up and gets one
            pub = run_cli(fleet, "topic", "pub", "ur10", "cli_test", '{"time": 1.5}', "--once")
            assert pub.returncode == 0, pub.stderr
            if echo.poll() is not None:
                break
        echoed, _ = echo.communicate(timeout=30)
    finally:
        echo.kill()
    assert json.loads(echoed)["message"] == {"time": 1.5}
    out = run_cli(fleet, "topic", "pub", "ur10", "clock", '{"time": "x"}', "--once")
    assert out.returncode == 2 and "not a Clock" in out.stderr


def test_frames_connect_the_arm_from_joint_states(fleet: FleetHandle) -> None:
    arm = ArmMotionCommander(fleet.session, "ur10")
    tool = arm.get_tool_pose("world").pose.position
    request = {"target_frame": "world", "source_frame": "generic_gripper_frame"}
    out = run_cli(fleet, "service", "call", "ur10", "frames", json.dumps(request), "--json")
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)["transform"]["translation"]
    assert abs(got["x"] - tool.x) < 1e-4 and abs(got["y"] - tool.y) < 1e-4
    assert abs(got["z"] - tool.z) < 1e-4
    out = run_cli(fleet, "frames", "echo", "ur10", "world", "tool0", "--count", "2", "-r", "10")
    lines = out.stdout.splitlines()
    assert out.returncode == 0 and len(lines) == 10, out.stdout + out.stderr
    assert lines[0].startswith("At time ") and lines[1].startswith("- Translation: [")
    assert lines[4].startswith("            in RPY (degree) [")


def test_plain_zenoh_subscriber_reads_joint_states_in_json(fleet: FleetHandle) -> None:
    """No project code: zenoh and json only, on the key the README gives."""
    script = textwrap.dedent(f"""
        import json, threading, zenoh
        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", '["{fleet.endpoint}"]')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
        got = []
        done = threading.Event()
        def on_sample(sample):
            got.append((str(sample.encoding), json.loads(sample.payload.to_string())))
            done.set()
        with zenoh.open(conf) as session:
            sub = session.declare_subscriber("grabber/ur10/json/joint_states", on_sample)
            assert done.wait(20), "no sample"
            encoding, message = got[0]
            print(encoding, message["name"][0], len(message["position"]))
    """)
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, cwd=ROOT
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["application/json", "shoulder_pan_joint", "6"]

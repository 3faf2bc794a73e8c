"""The CLI's pure parts, without a bus: readable output, the rule for naming keys, catalogue
names, the joint plot's span."""

from __future__ import annotations

import pytest

from objectgrabber.cli.common import CliExit, split_target
from objectgrabber.cli.output import dumps, interface_of_message, readable
from objectgrabber.cli.topic_commands import RateMeter, latched
from objectgrabber.recording import MIN_POSITION_SPAN, position_span
from robots.catalogue import load_object_catalogue
from schemas.codes import GrabberReturn


def test_codes_get_names_and_floats_are_rounded() -> None:
    result = {"return_code": 1, "message": "x", "computed_move_time": 0.024999999999999998}
    shown = readable(result, "grabber/ur10/object_grabber")
    assert shown["return_code_name"] == "FAILED_CANNOT_REACH"
    assert shown["computed_move_time"] == 0.025
    status = readable(
        {"status_list": [{"goal_id": "a", "status": 4}]}, "grabber/ur10/x/_action/status"
    )
    assert status["status_list"][0]["status_name"] == "SUCCEEDED"
    assert readable({"v": 3e-9}, None) == {"v": 3e-9}  # tiny values keep their digits
    assert readable({"return_code": 99}, "grabber/ur10/object_grabber")["return_code_name"] == "?"
    assert dumps({"limit": "≤ 4"}, compact=True) == '{"limit":"≤ 4"}'
    interface = interface_of_message("ObjectGrabberResult")
    assert interface is not None and interface.codes["return_code"] is GrabberReturn


@pytest.mark.parametrize(
    ("words", "fleet", "key", "rest"),
    [
        (["grabber/ur10/frames", "{}"], None, "grabber/ur10/frames", ["{}"]),
        (["ur10", "frames", "{}"], None, "grabber/ur10/frames", ["{}"]),
        (["frames", "{}"], "ur10", "grabber/ur10/frames", ["{}"]),
        (["ur10", "sim/reset"], None, "grabber/ur10/sim/reset", []),
    ],
)
def test_one_rule_for_naming_keys(
    words: list[str], fleet: str | None, key: str, rest: list[str]
) -> None:
    assert split_target(words, fleet, "service") == (key, rest)


def test_naming_errors_say_how_to_write_it() -> None:
    with pytest.raises(CliExit) as err:
        split_target(["frames", "{}"], None, "service")
    assert err.value.code == 2 and "frames --fleet FLEET" in err.value.message
    with pytest.raises(CliExit) as err:
        split_target(["gripper_id", "5"], None, "parameter", prefix="params")
    assert "grabber/FLEET/params/gripper_id" in err.value.message


def test_latched_keys_and_rate_meter() -> None:
    assert latched("grabber/ur10/object_grabber/_action/status")
    assert latched("grabber/ur10/hw/state")
    assert not latched("grabber/ur10/joint_states") and not latched("grabber/*/hw/state")
    meter = RateMeter(window=100)
    assert meter.stats() is None
    for i in range(11):
        meter.arrived(i * 0.01)
    stats = meter.stats()
    assert stats is not None and stats["rate"] == pytest.approx(100.0)
    assert stats["std_dev"] == pytest.approx(0.0, abs=1e-12) and stats["window"] == 10


def test_catalogue_knows_the_simulators_model_names() -> None:
    catalogue = load_object_catalogue()
    entry = catalogue.by_name("toy_block")
    assert entry is not None and entry.id == 1000
    assert catalogue.by_name("TOY_BLOCK_ID") is entry
    assert "1000 TOY_BLOCK_ID (toy_block)" in catalogue.known()


def test_joint_plot_has_a_minimum_span() -> None:
    lo, hi = position_span([1.0, 1.0008])
    assert hi - lo == pytest.approx(MIN_POSITION_SPAN) and lo < 1.0 < 1.0008 < hi
    lo, hi = position_span([0.0, 2.0])
    assert (lo, hi) == pytest.approx((-0.1, 2.1))

"""Robot and world data without a simulator: world-file errors and derived URDFs."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import msgspec
import pytest

from objectgrabber import example_task
from robots.spec import BoxGeometry, CollisionOverride, RobotSpecError, load_robot
from robots.urdf import derived_urdf_text
from robots.world_file import WorldFileError, load_world


def test_world_file_errors_say_what_is_known(tmp_path: Path) -> None:
    with pytest.raises(WorldFileError, match="cafe_table"):
        load_world("moon_base")
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'name = "bad"\n[[models]]\nname = "can"\npose = { xyz = [0, 0, 1] }\n'
        'shapes = [{ shape = "cylinder", size = [0.1, 0.2, 0.3] }]\n'
    )
    with pytest.raises(WorldFileError, match="diameter, height"):
        load_world(bad)
    assert [m.name for m in load_world("cafe_table").models] == ["table", "toy_block"]


def test_collision_overrides_replace_the_link_shapes() -> None:
    spec = load_robot("baxter")
    root = ET.fromstring(derived_urdf_text(spec))
    tips = {link.get("name"): link for link in root.iter("link")}
    for name in ("r_gripper_l_finger_tip", "r_gripper_r_finger_tip"):
        collisions = tips[name].findall("collision")
        assert len(collisions) == 1
        assert collisions[0].find("geometry/box") is not None
        assert tips[name].find("visual/geometry/mesh") is not None  # the visual is kept
    broken = msgspec.structs.replace(
        spec,
        collision_overrides=[
            CollisionOverride("r_gripper_thumb", BoxGeometry([0.01, 0.01, 0.01]), [0.0, 0.0, 0.0])
        ],
    )
    with pytest.raises(RobotSpecError, match="unknown link 'r_gripper_thumb'"):
        derived_urdf_text(broken)


def test_the_example_task_picks_the_block_where_the_world_file_puts_it() -> None:
    block = {m.name: m for m in load_world("cafe_table").models}["toy_block"]
    table = {m.name: m for m in load_world("cafe_table").models}["table"]
    top = table.pose.xyz[2] + table.shapes[0].xyz[2] + table.shapes[0].size[2] / 2
    resting = top + block.shapes[0].size[2] / 2
    assert block.pose.xyz[2] == pytest.approx(resting) == pytest.approx(0.7925)
    assert block.pose.xyz[:2] == pytest.approx(list(example_task.BLOCK_XY))
    assert block.pose.rpy[2] == pytest.approx(example_task.PICK_YAW)
    # the client's height is 0.4 mm below the resting centre (the original's number)
    assert resting - example_task.BLOCK_Z == pytest.approx(0.0004, abs=1e-9)


@pytest.mark.parametrize("robot", ["ur10", "baxter"])
def test_a_urdf_without_visuals_keeps_every_link_joint_and_collision(robot: str) -> None:
    """What cart_move loads (it never renders): the same model less its visual meshes."""
    spec = load_robot(robot)
    full = ET.fromstring(derived_urdf_text(spec))
    bare = ET.fromstring(derived_urdf_text(spec, visuals=False))
    assert full.findall(".//visual") and not bare.findall(".//visual")
    for part in ("link", "joint", "link/collision", "link/inertial"):
        assert len(bare.findall(part)) == len(full.findall(part)) > 0
    for link, twin in zip(full.iter("link"), bare.iter("link"), strict=True):
        assert [ET.tostring(c) for c in link.findall("collision")] == [
            ET.tostring(c) for c in twin.findall("collision")
        ]

"""The example task's numbers, in one place: where the toy block is picked up and dropped off.

The same numbers serve both robots (in ``system_ref_frame``, the floor under the robot):
pick-up at (0.5, −0.35, 0.7921) m with yaw 2.0011 rad (≈ 114.65°), drop-off at the same
position with yaw π.

Why 0.7921 and not 0.7925: the world file (``robots/worlds/cafe_table.toml``) spawns the
block resting on the table, its centre at the table top (0.775 m) plus half its height
(0.035 m / 2), 0.7925 m. The original client asked for 0.7921, 0.4 mm lower; we keep the client's
number, so a drop-off there presses 0.4 mm into the table, which the executor's goal tolerance
accepts (docs/robots.md, "The example task").
"""

from __future__ import annotations

import math

from objectgrabber.transforms import yaw_pose
from schemas.geometry import Header, PoseStamped

#: The block's centre on the table [m] (x, y), as the client gives it.
BLOCK_XY = (0.5, -0.35)
#: The client's height of the block's centre [m]: 0.4 mm below where it rests (0.7925).
BLOCK_Z = 0.7921
#: The block's yaw where it is picked up (its spawn yaw in the world file) [rad].
PICK_YAW = 2.0011
#: The block's yaw where it is dropped off [rad].
PLACE_YAW = math.pi


def block_pose(yaw: float, frame_id: str = "system_ref_frame") -> PoseStamped:
    """The block at the example's position with ``yaw`` [rad] about z."""
    return PoseStamped(yaw_pose(*BLOCK_XY, BLOCK_Z, yaw), Header(frame_id))


#: The pick-up pose of the example task.
PICK = block_pose(PICK_YAW)
#: The drop-off pose of the example task.
PLACE = block_pose(PLACE_YAW)

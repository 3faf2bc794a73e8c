#!/usr/bin/env python3
"""Stack one toy block on another: the camera finds both, the coordinator stacks them.

The cafe-table world holds one toy block; in simulation this example adds a second one beside
it (``--spawn``, the default) so that there are two to stack.

    python examples/stack_blocks.py --fleet ur10
"""

from __future__ import annotations

import sys

import zenoh

from examples.coordinator_common import parser, run_example, show
from objectgrabber.sdk import Coordinator, SimClient, object_pose
from robots.catalogue import load_object_catalogue
from schemas.codes import ObjectId
from schemas.sim import SpawnModel

#: Where the second block is put on the table [m, m, rad] when it is spawned.
SECOND_BLOCK = (0.66, -0.12, 0.4)


def spawn_second_block(sim: SimClient, surface_z: float) -> None:
    """Add a second toy block (the catalogue's size and mass) unless one is there already."""
    if "toy_block_2" in sim.list_models():
        return
    spec = load_object_catalogue()[ObjectId.TOY_BLOCK_ID]
    x, y, yaw = SECOND_BLOCK
    pose = object_pose(x, y, surface_z + spec.top, yaw).pose
    size = list(spec.shape.size)  # type: ignore[union-attr]
    sim.spawn_model(SpawnModel("toy_block_2", "box", size, spec.mass, pose, (0.2, 0.4, 0.9, 1.0)))


def main() -> int:
    p = parser(__doc__)
    p.add_argument("--no-spawn", action="store_true", help="do not add a second block")
    args = p.parse_args()

    def stack(cell: Coordinator, session: zenoh.Session) -> None:
        if not args.no_spawn:
            surface = cell.find_surface().pose.position.z
            spawn_second_block(SimClient(session, args.fleet), surface)
        show("stack", cell.stack(ObjectId.TOY_BLOCK_ID, on=ObjectId.TOY_BLOCK_ID))

    return run_example(args, stack)


if __name__ == "__main__":
    sys.exit(main())

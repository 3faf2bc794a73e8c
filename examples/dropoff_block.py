#!/usr/bin/env python3
"""Put the held toy block down on the table, then look where it ended.

python examples/acquire_block.py --fleet ur10     # first pick it up
python examples/dropoff_block.py --fleet ur10 --to 0.6 -0.2 90
"""

from __future__ import annotations

import math
import sys

import zenoh

from examples.coordinator_common import parser, run_example, show
from objectgrabber.sdk import Coordinator
from schemas.codes import ObjectId


def main() -> int:
    p = parser(__doc__)
    p.add_argument(
        "--to",
        nargs=3,
        type=float,
        default=[0.6, -0.2, 90.0],
        metavar=("X", "Y", "YAW_DEG"),
        help="where on the table [m, m, deg] (default 0.6 -0.2 90)",
    )
    args = p.parse_args()

    def drop_off(cell: Coordinator, session: zenoh.Session) -> None:
        x, y, yaw = args.to
        target = cell.on_table(ObjectId.TOY_BLOCK_ID, x, y, math.radians(yaw))
        show("drop-off", cell.drop_off(ObjectId.TOY_BLOCK_ID, target))

    return run_example(args, drop_off)


if __name__ == "__main__":
    sys.exit(main())

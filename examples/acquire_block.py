#!/usr/bin/env python3
"""Find the toy block on the table and pick it up: no pose is typed in, the camera finds it.

python examples/acquire_block.py --fleet ur10
"""

from __future__ import annotations

import sys

import zenoh

from examples.coordinator_common import parser, run_example, show
from objectgrabber.sdk import Coordinator
from schemas.codes import ObjectId


def acquire(cell: Coordinator, session: zenoh.Session) -> None:
    """Find the block, say where it is, pick it up."""
    where = cell.find(ObjectId.TOY_BLOCK_ID).pose.position
    print(f"the toy block is at ({where.x:.4f}, {where.y:.4f}, {where.z:.4f})", flush=True)
    show("grab", cell.grab(ObjectId.TOY_BLOCK_ID))


def main() -> int:
    return run_example(parser(__doc__).parse_args(), acquire)


if __name__ == "__main__":
    sys.exit(main())

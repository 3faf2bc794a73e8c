"""The grasp-knowledge service: ``python -m services.manip_query --fleet F``.

``{"object_id", "gripper_id", "query_code", "grasp_option", "approach_option", "depart_option"}``
→ ``{"valid_reply", "grasp_strategy_options", "gripper_pose_options"}``. Poses are the object
frame relative to the generic gripper frame; the same three relative poses (approach, grasp,
depart) applied to a *desired* object pose give the drop-off poses.
"""

from __future__ import annotations

import argparse
import sys

from compose.fleet import FleetSpec
from objectgrabber.bus.errors import ServiceError
from objectgrabber.bus.node import Node
from schemas import keys
from schemas.manip_query import ManipQueryReply, ManipQueryRequest
from services.manip_query.errors import ManipQueryError
from services.manip_query.knowledge import answer, default_catalogues
from services.runtime import run_node

#: Answers by question: the catalogues are fixed for the life of the process.
_answers: dict[tuple[int, ...], ManipQueryReply] = {}


def handle(request: ManipQueryRequest) -> ManipQueryReply:
    """Answer one question (memoised), mapping knowledge errors onto structured error replies."""
    key = (
        request.object_id,
        request.gripper_id,
        request.query_code,
        request.grasp_option,
        request.approach_option,
        request.depart_option,
    )
    reply = _answers.get(key)
    if reply is None:
        try:
            reply = answer(request)
        except ManipQueryError as exc:
            raise ServiceError(exc.code, str(exc)) from exc
        if len(_answers) < 100_000:
            _answers[key] = reply
    return reply


def setup(node: Node, fleet: FleetSpec, args: argparse.Namespace) -> None:
    """Load the catalogues once and serve queries (cheap: answered inline)."""
    default_catalogues()
    node.service(keys.MANIP_QUERY, ManipQueryRequest, handle)


def main() -> int:
    """Entry point."""
    return run_node(keys.MANIP_QUERY, setup, description=__doc__ or "")


if __name__ == "__main__":
    sys.exit(main())

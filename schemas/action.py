"""Action envelopes with ROS 2 semantics, carried on keys under ``<action>/_action/``.

The ``goal`` / ``result`` / ``feedback`` payloads are typed per action (see
:mod:`schemas.object_grabber`, :mod:`schemas.cart_move`, :mod:`schemas.trajectory`); on the wire
they are embedded as plain objects.
"""

from __future__ import annotations

from typing import Annotated, Any

import msgspec

#: A lowercase 36-character UUID string made by the client.
GoalId = Annotated[
    str,
    msgspec.Meta(pattern=r"^[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}$"),
]


#: A client's id: the last part of its liveliness token ``<action>/_action/client/<id>``.
ClientId = Annotated[str, msgspec.Meta(pattern=r"^([0-9a-f]{32})?$")]


class SendGoalRequest(msgspec.Struct, forbid_unknown_fields=True):
    """``send_goal`` query.

    ``deadline``: Unix time [s] after which the server must refuse the goal (the client has
    given up waiting for the acceptance by then); 0 = none. ``client_id``: the client's
    liveliness token; the server cancels the goal when that token disappears (the client
    died, froze or lost the router); "" = none.
    """

    goal_id: GoalId
    goal: dict[str, Any] = {}
    deadline: Annotated[float, msgspec.Meta(ge=0.0)] = 0.0
    client_id: ClientId = ""


class SendGoalReply(msgspec.Struct):
    """``send_goal`` reply; a busy one-at-a-time server answers ``accepted: false, "busy"``."""

    goal_id: str
    accepted: bool
    reason: str = ""


class GoalIdRequest(msgspec.Struct, forbid_unknown_fields=True):
    """``get_result`` query (and ``cancel_goal``, where ``""`` means every goal)."""

    goal_id: str


class ResultReply(msgspec.Struct):
    """``get_result`` reply: the goal's final status and its result, and how many feedback
    messages the server published for the goal before it (0: not counted)."""

    goal_id: str
    status: int
    result: Any
    feedback_count: int = 0


class CancelReply(msgspec.Struct):
    """``cancel_goal`` reply with ROS 2's return codes."""

    return_code: int
    goals_canceling: list[str] = []


class FeedbackMessage(msgspec.Struct):
    """``feedback/<goal_id>`` publication; ``seq`` counts the goal's feedback from 1."""

    goal_id: str
    feedback: Any
    seq: int = 0


class GoalStatusEntry(msgspec.Struct):
    """One goal's status in a ``status`` publication."""

    goal_id: str
    status: int


class StatusMessage(msgspec.Struct):
    """``status`` publication, on every change: the goals whose status changed. A query on
    ``status`` answers with every goal the server keeps."""

    status_list: list[GoalStatusEntry]

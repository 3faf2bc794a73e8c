"""Key-expression builders: everything of one fleet lives under ``grabber/<fleet>/``."""

from __future__ import annotations

import re

ROOT = "grabber"
_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")


def check_name(name: str, what: str = "fleet") -> str:
    """Return ``name`` if it is a valid key chunk, else raise ValueError."""
    if not _NAME.match(name):
        raise ValueError(f"{what} name {name!r} must match [A-Za-z0-9_-]+")
    return name


def fleet_prefix(fleet: str) -> str:
    """``grabber/<fleet>``."""
    return f"{ROOT}/{check_name(fleet)}"


def service_key(fleet: str, service: str) -> str:
    """``grabber/<fleet>/<service>`` (``service`` may contain ``/``, e.g. ``sim/reset``)."""
    return f"{fleet_prefix(fleet)}/{service}"


def liveliness_key(fleet: str, service: str) -> str:
    """The liveliness token of a running service: ``grabber/<fleet>/<service>``."""
    return service_key(fleet, service)


def param_key(fleet: str, name: str) -> str:
    """``grabber/<fleet>/params/<name>``."""
    return f"{fleet_prefix(fleet)}/params/{check_name(name, 'parameter')}"


def param_set_key(fleet: str, name: str) -> str:
    """``grabber/<fleet>/params/<name>/set``."""
    return f"{param_key(fleet, name)}/set"


def sim_key(fleet: str, operation: str) -> str:
    """``grabber/<fleet>/sim/<operation>``."""
    return f"{fleet_prefix(fleet)}/sim/{operation}"


def hw_key(fleet: str, operation: str) -> str:
    """``grabber/<fleet>/hw/<operation>`` (``vacuum``, ``fingers``, ``state``)."""
    return f"{fleet_prefix(fleet)}/hw/{operation}"


def action_key(action: str, part: str) -> str:
    """``<action>/_action/<part>`` for an action's base key (``send_goal``, ``status``, …)."""
    return f"{action}/_action/{part}"


def resolve(key: str, fleet: str | None) -> str:
    """A key as the CLI accepts it: absolute (``grabber/...``) or relative to ``fleet``."""
    if key.startswith(ROOT + "/") or fleet is None:
        return key
    return service_key(fleet, key.strip("/"))


MANIP_QUERY = "manip_query"
GRIPPER = "gripper"
OBJECT_GRABBER = "object_grabber"
CART_MOVE = "cart_move"
FOLLOW_JOINT_TRAJECTORY = "follow_joint_trajectory"
JOINT_STATES = "joint_states"
FRAMES = "frames"
CLOCK = "clock"
CAMERA_INFO = "camera/info"
CAMERA_DEPTH = "camera/depth"
OBJECT_FINDER = "object_finder"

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
    return f"{fleet_prefix(fleet)}/{PARAMS}/{check_name(name, 'parameter')}"


def param_set_key(fleet: str, name: str) -> str:
    """``grabber/<fleet>/params/<name>/set``."""
    return f"{param_key(fleet, name)}/{SET}"


def param_pattern() -> str:
    """``params/*``, relative to the fleet: reading any parameter."""
    return f"{PARAMS}/*"


def param_set_pattern() -> str:
    """``params/*/set``, relative to the fleet: setting any parameter."""
    return f"{PARAMS}/*/{SET}"


def sim(operation: str) -> str:
    """``sim/<operation>``, relative to the fleet (one of :data:`SIM_OPERATIONS`)."""
    return f"{SIM}/{operation}"


def hw(operation: str) -> str:
    """``hw/<operation>``, relative to the fleet (``vacuum``, ``fingers``, ``state``)."""
    return f"{HW}/{operation}"


def sim_key(fleet: str, operation: str) -> str:
    """``grabber/<fleet>/sim/<operation>``."""
    return service_key(fleet, sim(operation))


def hw_key(fleet: str, operation: str) -> str:
    """``grabber/<fleet>/hw/<operation>`` (``vacuum``, ``fingers``, ``state``)."""
    return service_key(fleet, hw(operation))


def action_key(action: str, part: str) -> str:
    """``<action>/_action/<part>`` for an action's base key (``send_goal``, ``status``, …)."""
    return f"{action}/{ACTION}/{part}"


def feedback_key(action: str, goal_id: str) -> str:
    """``<action>/_action/feedback/<goal_id>``: one goal's feedback publication."""
    return action_key(action, f"{FEEDBACK}/{goal_id}")


def supervisor_key(fleet: str, what: str) -> str:
    """``grabber/<fleet>/_supervisor/<what>``: the supervisor's own keys (state, control)."""
    return service_key(fleet, f"{SUPERVISOR}/{what}")


def node_info_key(fleet: str, name: str) -> str:
    """``grabber/<fleet>/_node/<name>``: what service ``name`` declares (a query)."""
    return service_key(fleet, f"{NODE}/{name}")


def node_info_pattern(fleet: str | None = None) -> str:
    """Every service's node-info key, of one fleet or of all (``grabber/*/_node/*``)."""
    return f"{fleet_prefix(fleet) if fleet else ROOT + '/*'}/{NODE}/*"


def params_key(fleet: str) -> str:
    """``grabber/<fleet>/params``: a query answers every parameter at once."""
    return service_key(fleet, PARAMS)


def json_mirror_key(fleet: str, topic: str) -> str:
    """``grabber/<fleet>/json/<topic>``: the publication ``topic`` in JSON, published while
    something subscribes to it (for Zenoh tools that cannot read msgpack)."""
    return service_key(fleet, f"{JSON_MIRROR}/{topic}")


def resolve(key: str, fleet: str | None) -> str:
    """A key as the CLI accepts it: absolute (``grabber/...``) or relative to ``fleet``."""
    if key.startswith(ROOT + "/") or fleet is None:
        return key
    return service_key(fleet, key.strip("/"))


# Services (also the names of their processes and liveliness tokens), actions and publications,
# relative to ``grabber/<fleet>/``.
PARAMS = "params"
#: The last chunk of a parameter's setter: ``params/<name>/set``.
SET = "set"
FRAMES = "frames"
MANIP_QUERY = "manip_query"
GRIPPER = "gripper"
EXECUTOR = "executor"
CART_MOVE = "cart_move"
OBJECT_GRABBER = "object_grabber"
FOLLOW_JOINT_TRAJECTORY = "follow_joint_trajectory"
JOINT_STATES = "joint_states"
CLOCK = "clock"
OBJECT_FINDER = "object_finder"
COORDINATOR = "coordinator"
CAMERA_INFO = "camera/info"
CAMERA_DEPTH = "camera/depth"
#: Every action of a fleet.
ACTIONS = (COORDINATOR, OBJECT_GRABBER, CART_MOVE, FOLLOW_JOINT_TRAJECTORY)

#: The chunk under which an action's parts live (``<action>/_action/<part>``).
ACTION = "_action"
# An action's parts (``<action>/_action/<part>``): three calls and two publications.
SEND_GOAL = "send_goal"
GET_RESULT = "get_result"
CANCEL_GOAL = "cancel_goal"
ACTION_CALLS = (SEND_GOAL, GET_RESULT, CANCEL_GOAL)
STATUS = "status"
FEEDBACK = "feedback"
#: The action server's liveliness token (``<action>/_action/server``).
SERVER = "server"
#: A client's liveliness token (``<action>/_action/client/<id>``): its goals end when it goes.
CLIENT = "client"

# The simulator's operations (``sim/<operation>``), served by the executor.
SIM = "sim"
GET_MODEL_STATE = "get_model_state"
SET_MODEL_STATE = "set_model_state"
LIST_MODELS = "list_models"
SPAWN_MODEL = "spawn_model"
DELETE_MODEL = "delete_model"
RESET = "reset"
SNAPSHOT = "snapshot"
SIM_OPERATIONS = (
    GET_MODEL_STATE,
    SET_MODEL_STATE,
    LIST_MODELS,
    SPAWN_MODEL,
    DELETE_MODEL,
    RESET,
    SNAPSHOT,
)

# The gripper hardware (``hw/<operation>``), served by the executor; ``state`` is a service and
# a publication.
HW = "hw"
VACUUM = "vacuum"
FINGERS = "fingers"
HW_STATE = "state"
HW_OPERATIONS = (VACUUM, FINGERS, HW_STATE)

#: The supervisor's keys (``_supervisor/<what>``).
SUPERVISOR = "_supervisor"
#: Each service's node info (``_node/<name>``).
NODE = "_node"
#: The JSON mirror of a fleet's publications (``json/<topic>``).
JSON_MIRROR = "json"
#: Publications whose current value a late subscriber can also ask for with a query on the
#: same key (as a ROS 2 transient-local topic gives it): an action's status, the gripper
#: hardware's state.
LATCHED_SUFFIXES = (f"{ACTION}/{STATUS}", f"{HW}/{HW_STATE}")

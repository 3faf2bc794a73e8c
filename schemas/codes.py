"""Codes and IDs, with the original system's numbers. The wire carries plain integers."""

from __future__ import annotations

from enum import IntEnum


class QueryCode(IntEnum):
    """manip_query ``query_code``."""

    TEST_PING = 0
    GRASP_STRATEGY_OPTIONS_QUERY = 1
    APPROACH_STRATEGY_OPTIONS_QUERY = 2
    DEPART_STRATEGY_OPTIONS_QUERY = 3
    GET_GRASP_POSE_TRANSFORMS = 10
    GET_APPROACH_POSE_TRANSFORMS = 11
    GET_DEPART_POSE_TRANSFORMS = 12


class Strategy(IntEnum):
    """Grasp, approach and depart strategies."""

    GRASP_FROM_ABOVE = 0
    GRASP_FROM_SIDE = 1
    APPROACH_Z_TOOL = 11
    DEPART_Z_TOOL = 12
    APPROACH_LATERAL_SLIDE = 21
    DEPART_LATERAL_SLIDE = 22


class GripperId(IntEnum):
    """Gripper IDs known to the original system (the catalogue may hold more)."""

    STICKY_FINGERS = 1
    YALE_GRIPPER_MODEL_T = 2
    ARIAC_VACUUM_GRIPPER = 3
    RETHINK_ELECTRIC_GRIPPER_RT = 4
    DUMMY_VACUUM_GRIPPER = 5


class ObjectId(IntEnum):
    """Object IDs known to the original system (the catalogue may hold more)."""

    TOY_BLOCK_ID = 1000
    COKE_CAN_UPRIGHT = 1001
    TABLE_SURFACE = 1002


class FindCode(IntEnum):
    """object_finder ``found_object_code``."""

    OBJECT_NOT_FOUND = 0
    OBJECT_FOUND = 1
    OBJECT_CODE_NOT_RECOGNIZED = 2


class GripperCommand(IntEnum):
    """gripper ``cmd_code``."""

    TEST_PING = 0
    GRASP = 1
    RELEASE = 2
    TEST_GRASP = 3
    GRASP_W_PARAMS = 4


class ActionCode(IntEnum):
    """object_grabber ``action_code``."""

    TEST_CODE = 0
    MOVE_TO_WAITING_POSE = 1
    CART_MOVE_CURRENT_TO_CART_GOAL = 10
    SET_SPEED_FACTOR = 11
    GRAB_OBJECT = 101
    DROPOFF_OBJECT = 102
    STRADDLE_OBJECT = 103


class GrabberReturn(IntEnum):
    """object_grabber result ``return_code``."""

    SUCCESS = 0
    FAILED_CANNOT_REACH = 1
    FAILED_CANNOT_APPROACH = 2
    FAILED_CANNOT_REACH_GRASP_POSE = 3
    FAILED_CANNOT_REACH_DEPART_POSE = 4
    FAILED_OBJECT_NOT_IN_GRIPPER = 5
    FAILED_OBJECT_UNKNOWN = 6
    OBJECT_GRABBER_BUSY = 7
    OBJECT_GRABBER_CANCELLED = 8
    FAILED_CANNOT_REACH_DESIRED_POSE = 9
    ACTION_CODE_UNKNOWN = 15
    GRIPPER_FAILURE = 18
    #: Ours, not the original's: a lower-layer service did not answer (crashed, restarting).
    LOWER_LAYER_UNAVAILABLE = 19
    #: Ours: the goal's speed_factor times the SET_SPEED_FACTOR setting is out of range.
    SPEED_FACTOR_OUT_OF_RANGE = 20
    NO_KNOWN_GRASP_OPTIONS_THIS_GRIPPER_AND_OBJECT = 21


class CartCommand(IntEnum):
    """cart_move ``command_code``."""

    ARM_TEST_MODE = 0
    GET_TOOL_POSE = 5
    GET_Q_DATA = 7
    PLAN_PATH_CURRENT_TO_WAITING_POSE = 20
    PLAN_JSPACE_PATH_CURRENT_TO_CART_GRIPPER_POSE = 21
    PLAN_PATH_CURRENT_TO_GOAL_GRIPPER_POSE = 22
    PLAN_PATH_CURRENT_TO_GOAL_DP_XYZ = 24
    PLAN_JSPACE_PATH_CURRENT_TO_QGOAL = 25
    TIME_RESCALE_PLANNED_TRAJECTORY = 40
    EXECUTE_PLANNED_PATH = 100


class CartReturn(IntEnum):
    """cart_move result ``return_code``."""

    SUCCESS = 0
    PATH_NOT_VALID = 7
    COMMAND_CODE_NOT_RECOGNIZED = 8
    NOT_FINISHED_BEFORE_TIMEOUT = 10


class TrajectoryError(IntEnum):
    """follow_joint_trajectory result ``error_code`` (control_msgs' numbers)."""

    SUCCESSFUL = 0
    INVALID_GOAL = -1
    INVALID_JOINTS = -2
    OLD_HEADER_TIMESTAMP = -3
    PATH_TOLERANCE_VIOLATED = -4
    GOAL_TOLERANCE_VIOLATED = -5


class GoalStatus(IntEnum):
    """Action goal status (ROS 2 action_msgs)."""

    UNKNOWN = 0
    ACCEPTED = 1
    EXECUTING = 2
    CANCELING = 3
    SUCCEEDED = 4
    CANCELED = 5
    ABORTED = 6


class CancelReturn(IntEnum):
    """cancel_goal ``return_code`` (ROS 2 action_msgs)."""

    ERROR_NONE = 0
    ERROR_REJECTED = 1
    ERROR_UNKNOWN_GOAL_ID = 2
    ERROR_GOAL_TERMINATED = 3


class ErrorCode:
    """The ``code`` strings of a structured error reply."""

    INVALID_REQUEST = "invalid_request"
    UNKNOWN_OBJECT = "unknown_object"
    UNKNOWN_GRIPPER = "unknown_gripper"
    UNKNOWN_FRAME = "unknown_frame"
    NOT_CONNECTED = "not_connected"
    UNKNOWN_PARAM = "unknown_param"
    READ_ONLY_PARAM = "read_only_param"
    UNKNOWN_MODEL = "unknown_model"
    UNKNOWN_GOAL = "unknown_goal"
    NO_DEPTH = "no_depth"
    MODEL_OVERLAP = "model_overlap"
    INTERNAL = "internal_error"
    UNAVAILABLE = "unavailable"


class ManipTask(IntEnum):
    """coordinator ``action_code`` (the original's ManipTask numbers)."""

    GET_PICKUP_POSE = 1
    FIND_TABLE_SURFACE = 2
    GRAB_OBJECT = 3
    DROPOFF_OBJECT = 4
    MANIP_OBJECT = 5
    MOVE_TO_PRE_POSE = 7
    STRADDLE_OBJECT = 8
    CART_MOVE_TO_GRIPPER_POSE = 9


class PerceptionSource(IntEnum):
    """coordinator ``perception_source``."""

    PCL_VISION = 1
    BLIND_MANIP = 2


class ManipReturn(IntEnum):
    """coordinator result ``manip_return_code``."""

    MANIP_SUCCESS = 0
    FAILED_PERCEPTION = 1
    FAILED_PICKUP_PLAN = 2
    FAILED_DROPOFF_PLAN = 3
    FAILED_PICKUP = 4
    FAILED_DROPOFF = 5
    DROPPED_OBJECT = 6
    ABORTED = 7
    PENDING = 8
    FAILED_MOVE = 9


class ManipFeedback(IntEnum):
    """coordinator feedback ``feedback_status``."""

    RECEIVED_NEW_TASK = 0
    PERCEPTION_BUSY = 1
    PICKUP_PLANNING_BUSY = 2
    PICKUP_MOTION_BUSY = 3
    DROPOFF_PLANNING_BUSY = 4
    DROPOFF_MOTION_BUSY = 5
    COMPLETED_MOVE = 8
    COMPLETED_DROPOFF = 9
    PREPOSE_MOVE_BUSY = 10
    MOVE_BUSY = 11
    PICKUP_SUCCESSFUL = 103

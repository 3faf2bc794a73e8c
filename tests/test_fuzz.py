"""Hostile input on every service and action key of a fleet of its own (hypothesis).

Random bytes, random JSON, wrong types, missing and unknown fields, huge and deeply nested
payloads, NaN and infinity, non-unit quaternions, out-of-range IDs and codes, in msgpack, JSON,
no encoding and encodings nobody speaks. Every query must get a reply, or a structured error
``{"code", "message"}``, within its timeout; an accepted goal must end (it is cancelled and its
result fetched, bounded). Afterwards every service still runs in the process it started in (no
crash, no restart), no service logged a traceback, and a grab still succeeds.

Valid-looking inputs do move the arm and change the world: that is why this fleet is its own;
the world, the parameters and the speed factor are put back afterwards.
"""

from __future__ import annotations

import collections
import math
import os
import shutil
import time
import uuid
from collections.abc import Callable, Iterator
from typing import Any

import msgspec
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from reliability_helpers import (
    JSON,
    MSGPACK,
    PICK,
    RawReply,
    decode_any,
    encode_json,
    encode_msgpack,
    raw_query,
    structured_error,
    wait_for,
)

from compose.testing import Fleet
from objectgrabber.bus.action import ActionClient
from objectgrabber.bus.errors import GoalRejectedError
from objectgrabber.bus.session import open_client
from objectgrabber.sdk import ObjectGrabber, SimClient
from schemas import keys
from schemas.codes import GoalStatus
from schemas.object_grabber import ObjectGrabberResult

pytestmark = pytest.mark.slow

#: Per-query timeout [s]: every query must be answered well within it.
TIMEOUT = 10.0
#: Rendering a large image takes seconds: snapshots get longer.
SNAPSHOT_TIMEOUT = 30.0
#: Examples per key (hypothesis ``max_examples``); the raw classics come on top.
EXAMPLES = 150
FEW = 40

ACTIONS = keys.ACTIONS
SIM_OPS = keys.SIM_OPERATIONS
HW_OPS = keys.HW_OPERATIONS
FRAMES = ("world", "system_ref_frame", "generic_gripper_frame", "tool0", "base_link")
MODELS = ("ur10", "table", "toy_block")
SPAWN_NAMES = tuple(f"fuzz_{i}" for i in range(30))
UR10_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)

#: Inputs tried, by key family, and their outcomes (``ok``, ``accepted``, error codes).
TRIED: collections.Counter[str] = collections.Counter()
OUTCOMES: collections.defaultdict[str, collections.Counter[str]] = collections.defaultdict(
    collections.Counter
)


class FuzzFleet:
    """The fuzz fleet, a client session and the PIDs its services started with."""

    def __init__(self, fleet: Fleet) -> None:
        self.fleet = fleet
        self.name = fleet.name
        self.prefix = f"grabber/{fleet.name}"
        self.session = open_client([fleet.endpoint])
        self.pids = fleet.pids()

    def key(self, relative: str) -> str:
        return f"{self.prefix}/{relative}"


@pytest.fixture(scope="module")
def fz(request: pytest.FixtureRequest) -> Iterator[FuzzFleet]:
    fleet = Fleet(
        "ur10", name=f"fuzz{os.getpid()}", overrides={"executor.rate": "max"}, ready_timeout=120
    )
    fleet.start()
    handle = FuzzFleet(fleet)
    started = time.monotonic()
    failures = request.session.testsfailed
    try:
        yield handle
    finally:
        took = time.monotonic() - started
        lines = [f"fuzz: {sum(TRIED.values())} inputs in {took:.1f} s"]
        for family, count in sorted(TRIED.items()):
            seen = ", ".join(f"{k} {n}" for k, n in OUTCOMES[family].most_common(6))
            lines.append(f"  {family:42s} {count:5d}  ({seen})")
        capture = request.config.pluginmanager.getplugin("capturemanager")
        with capture.global_and_fixture_disabled():
            print("\n" + "\n".join(lines))
        handle.session.close()
        fleet.stop()
        if request.session.testsfailed == failures:
            shutil.rmtree(fleet.run_root, ignore_errors=True)


# ---------------------------------------------------------------- strategies

FLOATS = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from(
    [math.nan, math.inf, -math.inf, 1e308, -1e308, 1e9, 1e9 + 1, -0.0, 5e-324]
)
INTS = st.integers() | st.sampled_from(
    [-1, 0, 1, 2**31, -(2**31) - 1, 2**63 - 1, -(2**63), 2**64 - 1, 2**64, 10**30]
)
TEXT = st.text(max_size=40) | st.sampled_from(["", "\x00", "é" * 50, "../../etc", "*", "**"])


def _deep(depth: int) -> Any:
    value: Any = 0
    for i in range(depth):
        value = [value] if i % 2 else {"a": value}
    return value


#: Big values (picked by index: hypothesis would print them whole).
BIG: list[Any] = [_deep(300), "x" * 300_000, list(range(50_000))]
#: Any hostile value a field might get.
HOSTILE: st.SearchStrategy[Any] = st.one_of(
    st.none(),
    st.booleans(),
    INTS,
    FLOATS,
    TEXT,
    st.lists(FLOATS, max_size=8),
    st.dictionaries(TEXT, INTS, max_size=3),
    st.sampled_from(range(len(BIG))).map(BIG.__getitem__),
)

JSON_VALUES: st.SearchStrategy[Any] = st.recursive(
    st.none() | st.booleans() | INTS | FLOATS | TEXT,
    lambda children: st.lists(children, max_size=5) | st.dictionaries(TEXT, children, max_size=5),
    max_leaves=25,
)


def weighted(*choices: tuple[int, st.SearchStrategy[Any]]) -> st.SearchStrategy[Any]:
    """Each strategy with its weight (``st.one_of`` flattens nested unions into equal shares)."""
    pool = [strategy for weight, strategy in choices for _ in range(weight)]
    return st.sampled_from(range(len(pool))).flatmap(pool.__getitem__)


class Values:
    """Field values: plausible ones only (``hostile=False``) or mixed with hostile ones."""

    def __init__(self, hostile: bool) -> None:
        self.hostile = hostile

    def num(self, low: float, high: float) -> st.SearchStrategy[float]:
        """A float in [low, high], or (one time in four) a hostile one."""
        plain = st.floats(low, high)
        return weighted((3, plain), (1, FLOATS)) if self.hostile else plain

    def one(self, *choices: Any) -> st.SearchStrategy[Any]:
        """One of ``choices``, or (one time in four) any int."""
        plain = st.sampled_from(choices)
        return weighted((3, plain), (1, INTS)) if self.hostile else plain

    def name(self, *choices: str) -> st.SearchStrategy[str]:
        """One of ``choices``, or (one time in four) any text."""
        plain = st.sampled_from(choices)
        return weighted((3, plain), (1, TEXT)) if self.hostile else plain

    def nums(self, low: float, high: float, size: int) -> st.SearchStrategy[list[float]]:
        """``size`` floats, or any number of them."""
        exact = st.lists(self.num(low, high), min_size=size, max_size=size)
        if not self.hostile:
            return exact
        return weighted((3, exact), (1, st.lists(self.num(low, high), max_size=size + 2)))

    def quaternion(self) -> st.SearchStrategy[dict[str, Any]]:
        """Unit; or nearly unit (normalised by the services), far from unit, or broken."""

        def build(q: list[float], scale: float) -> dict[str, Any]:
            norm = math.sqrt(sum(c * c for c in q))
            q = [c / norm * scale for c in q] if norm > 1e-3 else [0.0, 0.0, 0.0, scale]
            return dict(zip("xyzw", q, strict=True))

        comps = st.lists(st.floats(-1, 1), min_size=4, max_size=4)
        if not self.hostile:
            return st.builds(build, comps, st.just(1.0))
        scales = st.sampled_from([1.0, 1.005, 0.995, 1.02, 0.5, 0.0])
        broken = st.fixed_dictionaries({c: FLOATS for c in "xyzw"})
        return weighted((3, st.builds(build, comps, scales)), (1, broken))

    def pose(self) -> st.SearchStrategy[dict[str, Any]]:
        """A pose near the table (world or system_ref_frame)."""
        position = st.fixed_dictionaries(
            {"x": self.num(0.2, 1.0), "y": self.num(-0.6, 0.6), "z": self.num(0.75, 1.3)}
        )
        return st.fixed_dictionaries({"position": position, "orientation": self.quaternion()})

    def pose_stamped(self) -> st.SearchStrategy[dict[str, Any]]:
        header = st.fixed_dictionaries({"frame_id": self.name(*FRAMES), "stamp": self.num(0, 10)})
        return st.fixed_dictionaries({"header": header, "pose": self.pose()})


def templates(v: Values) -> dict[str, st.SearchStrategy[dict[str, Any]]]:
    """Request messages of every service (plausible with ``v.hostile`` False)."""
    return {
        "frames": st.fixed_dictionaries(
            {"target_frame": v.name(*FRAMES), "source_frame": v.name(*FRAMES)}
        ),
        "manip_query": st.fixed_dictionaries(
            {
                "object_id": v.one(1000, 1001, 1002, 999),
                "gripper_id": v.one(0, 1, 2, 3, 4, 5, 6),
                "query_code": v.one(0, 1, 2, 3, 10, 11, 12, 4),
                "grasp_option": v.one(-1, 0, 1, 2),
                "approach_option": v.one(-1, 11, 21, 12),
                "depart_option": v.one(-1, 12, 22, 11),
            }
        ),
        "gripper": st.fixed_dictionaries(
            {
                "cmd_code": v.one(0, 1, 2, 3, 4, 5, -1),
                "test_upper_val": v.num(-0.1, 0.2),
                "test_lower_val": v.num(-1, 100),
            }
        ),
        keys.sim(keys.GET_MODEL_STATE): st.fixed_dictionaries(
            {"model_name": v.name(*MODELS, "nope")}
        ),
        keys.sim(keys.DELETE_MODEL): st.fixed_dictionaries(
            {"model_name": v.name(*SPAWN_NAMES, "toy_block", "ur10", "nope")}
        ),
        keys.sim(keys.SET_MODEL_STATE): st.fixed_dictionaries(
            {"model_name": v.name(*MODELS, *SPAWN_NAMES[:10]), "pose": v.pose()}
        ),
        keys.sim(keys.SPAWN_MODEL): st.builds(
            lambda body, shape: {**body, **shape},
            st.fixed_dictionaries(
                {
                    "model_name": v.name(*SPAWN_NAMES, "toy_block"),
                    "mass": v.num(0, 2),
                    "pose": v.pose(),
                    "color": v.nums(0, 1, 4),
                }
            ),
            st.fixed_dictionaries({"shape": v.name("box"), "size": v.nums(0.005, 0.1, 3)})
            | st.fixed_dictionaries({"shape": v.name("cylinder"), "size": v.nums(0.005, 0.1, 2)}),
        ),
        keys.sim(keys.LIST_MODELS): st.just({}),
        keys.sim(keys.RESET): st.just({}),
        keys.sim(keys.SNAPSHOT): st.fixed_dictionaries(
            {
                "width": v.one(16, 64, 100, 15, 0),
                "height": v.one(16, 48, 100, 15, 0),
                "eye": v.nums(-3, 3, 3),
                "target": v.nums(-3, 3, 3),
            }
        ),
        keys.hw(keys.VACUUM): st.fixed_dictionaries({"enable": st.booleans()}),
        keys.hw(keys.FINGERS): st.fixed_dictionaries(
            {"position": v.num(0, 0.1), "max_effort": v.num(0, 50)}
        ),
        keys.hw(keys.HW_STATE): st.just({}),
        "params": st.fixed_dictionaries({"value": v.one(0, 1, 2, 3, 4, 5, 6, True, "1", 1.0)}),
    }


def goals(v: Values) -> dict[str, st.SearchStrategy[dict[str, Any]]]:
    """Goals of every action (plausible with ``v.hostile`` False)."""
    point = st.fixed_dictionaries(
        {
            "positions": v.nums(-3, 3, 6),
            "time_from_start": v.num(0, 2),
            "velocities": v.nums(-1, 1, 6) | st.just([]),
            "accelerations": v.nums(-1, 1, 6) | st.just([]),
        }
    )
    joints = st.just(list(UR10_JOINTS)) | st.lists(v.name(*UR10_JOINTS), max_size=7)
    return {
        "coordinator": st.fixed_dictionaries(
            {
                "action_code": v.one(1, 2, 3, 4, 5, 7, 8, 9, 6),
                "object_code": v.one(1000, 1001, 1002, 0, 7),
                "perception_source": v.one(1, 2, 3),
                "pickup_frame": v.pose_stamped() | st.none(),
                "dropoff_frame": v.pose_stamped() | st.none(),
                "stack_on": v.one(0, 1000, 7),
                "speed_factor": v.num(0.5, 4.0),
            }
        ),
        "object_grabber": st.fixed_dictionaries(
            {
                "action_code": v.one(0, 1, 10, 11, 15, 101, 102, 103),
                "object_id": v.one(1000, 1001, 1002, 7),
                "object_frame": v.pose_stamped() | st.none(),
                "grasp_option": v.one(-1, 0, 1, 2),
                "speed_factor": v.num(0.5, 4.0),
            }
        ),
        "cart_move": st.fixed_dictionaries(
            {
                "command_code": v.one(0, 5, 7, 20, 21, 22, 24, 25, 40, 100, 3),
                "des_pose_gripper": v.pose_stamped() | st.none(),
                "arm_dp": v.nums(-0.2, 0.2, 3),
                "q_goal": v.nums(-3, 3, 6),
                "q_start": v.nums(-3, 3, 6) | st.just([]),
                "time_scale_stretch_factor": v.num(0.5, 3),
                "speed_factor": v.num(0.5, 4),
                "plan_id": v.name("", "plan-1", "nope"),
            }
        ),
        "follow_joint_trajectory": st.fixed_dictionaries(
            {
                "trajectory": st.fixed_dictionaries(
                    {"joint_names": joints, "points": st.lists(point, max_size=4)}
                )
            }
        ),
    }


PLAUSIBLE, MIXED = Values(hostile=False), Values(hostile=True)
TEMPLATES = {k: (t, templates(MIXED)[k]) for k, t in templates(PLAUSIBLE).items()}
GOALS = {k: (g, goals(MIXED)[k]) for k, g in goals(PLAUSIBLE).items()}


def mutated(
    variants: tuple[st.SearchStrategy[dict[str, Any]], st.SearchStrategy[dict[str, Any]]],
) -> st.SearchStrategy[Any]:
    """A plausible message; or a mixed one with a field replaced, removed or added; or any JSON."""
    plausible, mixed = variants

    def mutate(msg: dict[str, Any], how: int, pick: int, value: Any, name: str) -> Any:
        msg = dict(msg)
        fields = sorted(msg)
        if how == 1 and fields:
            msg[fields[pick % len(fields)]] = value
        elif how == 2 and fields:
            del msg[fields[pick % len(fields)]]
        elif how == 3:
            msg[name or "extra"] = value
        return msg

    hostile = st.builds(mutate, mixed, st.integers(0, 3), st.integers(0, 99), HOSTILE, TEXT)
    return weighted((2, plausible), (2, hostile), (1, JSON_VALUES.filter(bool)))


def goal_id() -> st.SearchStrategy[Any]:
    return weighted((6, st.uuids().map(str)), (1, st.just("")), (1, TEXT), (2, HOSTILE))


ENCODINGS = st.sampled_from([JSON, MSGPACK, None, "text/plain", "application/octet-stream"])


def wire(message: Any, encoding: str | None) -> bytes:
    """``message`` as the payload of a query in ``encoding`` (msgpack where it can)."""
    if encoding == MSGPACK:
        packed = encode_msgpack(message)
        if packed is not None:
            return packed
    return encode_json(message)


#: Raw payloads every key gets, in every encoding.
CLASSICS: list[bytes | None] = [
    None,
    b"",
    b"\xff\xfe\x00garbage",
    b"{",
    b"null",
    b"[]",
    b'{"a": NaN}',
    b"[" * 100_000 + b"]" * 100_000,
    b'{"a":' * 50_000 + b"0" + b"}" * 50_000,
    b"\x91" * 100_000 + b"\xc0",
    b"\xdd\xff\xff\xff\xff",  # msgpack array claiming 4 G items
    b"\xdb\x7f\xff\xff\xff",  # msgpack str claiming 2 GB
    b'{"x": "' + b"a" * (2 << 20) + b'"}',  # over the 1 MB limit
]


# ---------------------------------------------------------------- checks


def check(reply: RawReply, key: str) -> None:
    """A reply (decodable in its encoding) or a structured error, never silence."""
    assert reply.kind != "none", f"no reply on {key} (in {reply.seconds:.2f} s)"
    if reply.kind == "err":
        structured_error(reply)
    else:
        decode_any(reply.payload, reply.encoding)


def ask(fz: FuzzFleet, relative: str, payload: bytes | None, encoding: str | None) -> RawReply:
    """One hostile query, checked."""
    timeout = SNAPSHOT_TIMEOUT if relative == keys.sim(keys.SNAPSHOT) else TIMEOUT
    key = fz.key(relative)
    reply = raw_query(fz.session, key, payload, encoding, timeout)
    check(reply, key)
    family = relative.split("/", 1)[0] if relative.startswith("params") else relative
    TRIED[family] += 1
    OUTCOMES[family][reply.kind if reply.kind == "ok" else structured_error(reply)["code"]] += 1
    return reply


def finish_goal(fz: FuzzFleet, action: str, gid: str) -> None:
    """Cancel an accepted goal and fetch its result (bounded): accepted goals must end."""
    base = fz.key(f"{action}/_action")
    body = encode_json({"goal_id": gid})
    check(raw_query(fz.session, f"{base}/cancel_goal", body, JSON, TIMEOUT), base)
    reply = raw_query(fz.session, f"{base}/get_result", body, JSON, 60.0)
    check(reply, f"{base}/get_result")
    assert reply.kind == "ok", structured_error(reply)
    result = decode_any(reply.payload, reply.encoding)
    assert result["status"] in (GoalStatus.SUCCEEDED, GoalStatus.ABORTED, GoalStatus.CANCELED)


def fuzz(examples: int = EXAMPLES) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """Hypothesis settings for process-level fuzzing: no deadline, bounded examples."""
    return settings(
        max_examples=examples,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
        database=None,
    )


# ---------------------------------------------------------------- services


@pytest.mark.parametrize(
    "relative", ["params", "frames", "manip_query", "gripper"] + [keys.sim(op) for op in SIM_OPS]
    + [keys.hw(op) for op in HW_OPS] + [keys.action_key(a, p) for a in ACTIONS
    for p in keys.ACTION_CALLS],
)  # fmt: skip
def test_raw_classics(fz: FuzzFleet, relative: str) -> None:
    """Garbage, truncated, huge and deeply nested payloads in every encoding, on every key."""
    key = "params/gripper_id/set" if relative == "params" else relative
    for payload in CLASSICS:
        for encoding in (JSON, MSGPACK, None, "text/plain", "image/png"):
            reply = ask(fz, key, payload, encoding)
            if relative.endswith("/send_goal") and reply.kind == "ok":
                body = decode_any(reply.payload, reply.encoding)
                assert not body.get("accepted"), (payload, body)


def test_integers_beyond_64_bits_are_invalid(fz: FuzzFleet) -> None:
    """JSON carries any integer, msgpack only 64-bit ones: a bigger one is ``invalid_request``
    (it once reached object_grabber, which could not pass it on to manip_query)."""
    goal = {"action_code": 101, "object_id": 10**30, "object_frame": msgspec.to_builtins(PICK)}
    for relative, message in (
        ("object_grabber/_action/send_goal", {"goal_id": str(uuid.uuid4()), "goal": goal}),
        ("manip_query", {"object_id": 2**64, "gripper_id": 1, "query_code": 1}),
    ):
        reply = ask(fz, relative, encode_json(message), JSON)
        assert reply.kind == "err", decode_any(reply.payload, reply.encoding)
        assert structured_error(reply)["code"] == "invalid_request"
    ok = {"object_id": 2**63 - 1, "gripper_id": 1, "query_code": 1}
    assert structured_error(ask(fz, "manip_query", encode_json(ok), JSON))["code"] == (
        "unknown_object"
    )


def test_wildcard_queries_run_nothing(fz: FuzzFleet) -> None:
    """A wildcard query reaches every service it matches: each refuses it, so it resets no
    world, cancels no goal and sets no parameter (it used to run ``sim/reset``)."""
    sim = SimClient(fz.session, fz.name)
    sim.reset()
    block = sim.get_model_state("toy_block")
    moved = msgspec.structs.replace(
        block, position=msgspec.structs.replace(block.position, x=block.position.x + 0.05)
    )
    sim.set_model_state("toy_block", moved)
    for relative in ("**", "sim/*", "*/_action/cancel_goal", "params/*/set", "hw/*"):
        for body in ({}, {"goal_id": ""}, {"value": 4}, {"enable": True}):
            replies = list(
                fz.session.get(
                    fz.key(relative),
                    payload=encode_json(body),
                    encoding=JSON,
                    timeout=TIMEOUT,
                    consolidation=zenoh.ConsolidationMode.NONE,
                )
            )
            assert replies, relative
            for reply in replies:
                if reply.ok is not None:  # only read-only state answers wildcards
                    where = str(reply.ok.key_expr)
                    assert where.endswith("/_supervisor/state") or "/_node/" in where, where
                    continue
                assert reply.err is not None
                err = RawReply("err", reply.err.payload.to_bytes(), str(reply.err.encoding), 0)
                # refused; get_result (read-only) looks the goal up
                assert structured_error(err)["code"] in ("invalid_request", "unknown_goal")
            TRIED["wildcards"] += 1
    after = sim.get_model_state("toy_block")
    assert after.position.x == pytest.approx(moved.position.x, abs=1e-4), "sim/reset ran"
    value = decode_any(ask(fz, "params/gripper_id", None, None).payload, JSON)["value"]
    assert value == 1
    sim.reset()


@fuzz()
@given(
    name=st.sampled_from(["gripper_id", "nope"]) | st.from_regex(r"\A[A-Za-z0-9_\-]{1,30}\Z"),
    suffix=st.sampled_from(["", "/set", "/set/x", "/get"]),
    body=mutated(TEMPLATES["params"]),
    encoding=ENCODINGS,
    empty=st.booleans(),
)
def test_params(
    fz: FuzzFleet, name: str, suffix: str, body: Any, encoding: str | None, empty: bool
) -> None:
    try:
        ask(fz, f"params/{name}{suffix}", None if empty else wire(body, encoding), encoding)
    finally:
        if name == "gripper_id" and suffix == "/set":
            ask(fz, "params/gripper_id/set", encode_json({"value": 1}), JSON)


@pytest.mark.parametrize(
    "relative",
    ["frames", "manip_query", "gripper"]
    + [keys.sim(op) for op in SIM_OPS if op != keys.SNAPSHOT]
    + [keys.hw(op) for op in HW_OPS],
)
def test_service(fz: FuzzFleet, relative: str) -> None:
    """Mutated plausible requests (any encoding) on one service key."""

    @fuzz()
    @given(body=mutated(TEMPLATES[relative]), encoding=ENCODINGS)
    def run(body: Any, encoding: str | None) -> None:
        ask(fz, relative, wire(body, encoding), encoding)

    run()


def test_snapshot(fz: FuzzFleet) -> None:
    """Snapshots render for seconds at most; fewer examples."""

    @fuzz(FEW)
    @given(body=mutated(TEMPLATES[keys.sim(keys.SNAPSHOT)]), encoding=ENCODINGS)
    def run(body: Any, encoding: str | None) -> None:
        ask(fz, keys.sim(keys.SNAPSHOT), wire(body, encoding), encoding)

    run()


# ---------------------------------------------------------------- actions


@pytest.mark.parametrize("action", ACTIONS)
def test_send_goal(fz: FuzzFleet, action: str) -> None:
    """Mutated goals; an accepted one is cancelled and must end with a result."""

    def envelope(gid: Any, goal: Any, how: int) -> Any:
        if how == 0:
            return goal  # the goal without its envelope
        message = {"goal_id": gid, "goal": goal}
        return {**message, "extra": 1} if how == 1 else message

    plausible = st.fixed_dictionaries({"goal_id": st.uuids().map(str), "goal": GOALS[action][0]})
    hostile = st.builds(envelope, goal_id(), mutated(GOALS[action]), st.integers(0, 9))

    @fuzz()
    @given(
        message=weighted((1, plausible), (1, hostile)),
        encoding=weighted((3, st.sampled_from([JSON, MSGPACK])), (1, ENCODINGS)),
    )
    def run(message: Any, encoding: str | None) -> None:
        reply = ask(fz, f"{action}/_action/send_goal", wire(message, encoding), encoding)
        if reply.kind == "ok":
            body = decode_any(reply.payload, reply.encoding)
            if body["accepted"]:
                OUTCOMES[f"{action}/_action/send_goal"]["accepted"] += 1
                finish_goal(fz, action, body["goal_id"])
            else:
                assert body["reason"], body

    run()


@pytest.mark.parametrize("action", ACTIONS)
@pytest.mark.parametrize("part", ["get_result", "cancel_goal"])
def test_goal_id_keys(fz: FuzzFleet, action: str, part: str) -> None:
    """get_result and cancel_goal with any goal id: a reply or ``unknown_goal``, at once."""

    @fuzz()
    @given(
        body=mutated(
            (
                st.fixed_dictionaries({"goal_id": st.uuids().map(str)}),
                st.fixed_dictionaries({"goal_id": goal_id()}),
            )
        ),
        encoding=ENCODINGS,
    )
    def run(body: Any, encoding: str | None) -> None:
        reply = ask(fz, f"{action}/_action/{part}", wire(body, encoding), encoding)
        assert reply.seconds < 2.0, reply

    run()


# ---------------------------------------------------------------- afterwards


def test_every_service_survived(fz: FuzzFleet) -> None:
    """Same processes as at the start, no tracebacks, world restored, and a grab works."""
    assert fz.fleet.pids() == fz.pids, "a service was restarted: it crashed on some input"
    assert set(fz.fleet.states().values()) == {"ready"}, fz.fleet.states()
    errors = {service: tracebacks(fz.fleet.log(service)) for service in fz.pids}
    assert not any(errors.values()), f"unexpected exceptions: {errors}"
    restore(fz)
    grabber = ObjectGrabber(fz.session, fz.name, timeout=60)
    assert grabber.grab(1000, PICK).return_code == 0


def tracebacks(log: str) -> list[str]:
    """The last line (the exception) and the line before of every traceback in a log."""
    lines = [line.split(" ", 1)[-1] for line in log.splitlines()]
    found: list[str] = []
    for i, line in enumerate(lines):
        if line.startswith("Traceback"):
            end = next(
                (j for j in range(i + 1, len(lines)) if not lines[j].startswith((" ", "^"))),
                len(lines) - 1,
            )
            found.append(" | ".join(lines[max(i, end - 2) : end + 1]))
    return found


def restore(fz: FuzzFleet) -> None:
    """Cancel every goal, restore the speed factor and gripper_id, delete spawned models and
    reset the world."""
    for action in ACTIONS:
        ActionClient(fz.session, fz.key(action)).cancel("")
    og: ActionClient[Any, ObjectGrabberResult] = ActionClient(
        fz.session, fz.key("object_grabber"), ObjectGrabberResult
    )
    follow: ActionClient[Any, Any] = ActionClient(fz.session, fz.key("follow_joint_trajectory"))
    wait_for(lambda: _accepted(og, {"action_code": 11, "speed_factor": 1.0}), 30, "grabber idle")
    empty: dict[str, Any] = {"trajectory": {"joint_names": [], "points": []}}
    wait_for(lambda: _accepted(follow, empty), 30, "executor idle")
    ask(fz, "params/gripper_id/set", encode_json({"value": 1}), JSON)
    sim = SimClient(fz.session, fz.name)
    for model in sim.list_models():
        if model not in MODELS:
            sim.delete_model(model)
    sim.reset()


def _accepted(client: ActionClient[Any, Any], goal: dict[str, Any]) -> bool:
    """Whether ``goal`` was accepted (it then ran to its end); False while the server is busy."""
    try:
        client.run(goal, timeout=30)
    except GoalRejectedError as exc:
        assert exc.reason == "busy", exc
        return False
    return True

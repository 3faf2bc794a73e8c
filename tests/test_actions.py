"""Process level: actions with ROS 2 semantics against a real action server process."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
from conftest import Bus, run_cli, wait_until
from fixtures.countdown import CountdownFeedback, CountdownResult

from objectgrabber.bus.action import ActionClient, new_goal_id
from objectgrabber.bus.errors import GoalRejectedError, ServerGoneError, ServiceError
from objectgrabber.bus.service import ServiceClient
from objectgrabber.bus.subscriber import Subscriber
from schemas import keys
from schemas.action import StatusMessage
from schemas.codes import CancelReturn, GoalStatus

KEY = "grabber/t/countdown"


@pytest.fixture
def server(bus: Bus) -> Iterator[Bus]:
    bus.server = bus.service("tests.fixtures.countdown", "t", "--fleet-file", "compose/ur10.toml")  # type: ignore[attr-defined]
    yield bus


def client(bus: Bus) -> ActionClient[Any, CountdownResult]:
    return client_of(bus.session)


def client_of(session: Any) -> ActionClient[Any, CountdownResult]:
    return ActionClient(session, KEY, CountdownResult, CountdownFeedback)


def test_accept_feedback_in_order_and_result(server: Bus) -> None:
    seen: list[int] = []
    outcome = client(server).run(
        {"steps": 8, "period": 0.02}, feedback=lambda f: seen.append(f.remaining), timeout=10
    )
    assert outcome.status == GoalStatus.SUCCEEDED
    assert outcome.result == CountdownResult(0, "done", 8)
    assert seen == [7, 6, 5, 4, 3, 2, 1, 0]


def test_every_feedback_arrives_before_the_result(server: Bus) -> None:
    """A goal that publishes its feedback in a burst and ends at once: feedback and result take
    separate paths, yet when ``result()`` returns every feedback message has been delivered."""
    c = client(server)
    for _ in range(20):
        seen: list[CountdownFeedback] = []
        outcome = c.run({"steps": 5, "period": 0.0}, feedback=seen.append, timeout=10)
        assert [f.remaining for f in seen] == [4, 3, 2, 1, 0]
        assert outcome.feedback_count == 5


def test_nonzero_code_ends_aborted(server: Bus) -> None:
    outcome = client(server).run({"steps": 1, "period": 0.01, "fail": True}, timeout=10)
    assert outcome.status == GoalStatus.ABORTED and outcome.result.return_code == 3


def running_goal(c: ActionClient[Any, CountdownResult], steps: int) -> Any:
    """A goal of ``steps`` 10 ms steps, returned once its first feedback arrived (it runs)."""
    started = threading.Event()
    goal = c.send_goal({"steps": steps, "period": 0.01}, lambda fb: started.set())
    assert started.wait(5), "no feedback"
    return goal


def test_cancel_mid_goal(server: Bus) -> None:
    c = client(server)
    goal = running_goal(c, 1000)
    reply = goal.cancel()
    assert reply.return_code == CancelReturn.ERROR_NONE and reply.goals_canceling == [goal.goal_id]
    outcome = goal.result(timeout=5)
    assert outcome.status == GoalStatus.CANCELED and outcome.result.return_code == 8
    # cancelling a finished goal, and an unknown one
    assert c.cancel(goal.goal_id).return_code == CancelReturn.ERROR_GOAL_TERMINATED
    assert c.cancel(new_goal_id()).return_code == CancelReturn.ERROR_UNKNOWN_GOAL_ID


def test_busy_rejection(server: Bus) -> None:
    c = client(server)
    goal = c.send_goal({"steps": 20, "period": 0.02})
    with pytest.raises(GoalRejectedError, match="busy"):
        c.send_goal({"steps": 1})
    assert goal.result(timeout=10).status == GoalStatus.SUCCEEDED


def test_unknown_goal_id_and_invalid_goal(server: Bus) -> None:
    get = ServiceClient[Any](server.session, KEY + "/_action/get_result")
    with pytest.raises(ServiceError) as err:
        get.call({"goal_id": new_goal_id()})
    assert err.value.code == "unknown_goal"
    send = ServiceClient[Any](server.session, KEY + "/_action/send_goal")
    with pytest.raises(ServiceError) as err:
        send.call({"goal_id": new_goal_id(), "goal": {"steps": "many"}})
    assert err.value.code == "invalid_request"
    with pytest.raises(ServiceError) as err:
        send.call({"goal_id": "not-a-uuid", "goal": {"steps": 1}})
    assert err.value.code == "invalid_request"


def test_result_kept_after_the_goal_ends(server: Bus) -> None:
    c = client(server)
    goal = c.send_goal({"steps": 1, "period": 0.01})
    first = goal.result(timeout=5)
    get = ServiceClient[Any](server.session, KEY + "/_action/get_result")
    again = get.call({"goal_id": first.goal_id})
    assert again["status"] == GoalStatus.SUCCEEDED and again["result"]["counted"] == 1


def test_status_publication(server: Bus) -> None:
    statuses: list[StatusMessage] = []
    sub = Subscriber(
        server.session, keys.action_key(KEY, keys.STATUS), StatusMessage, statuses.append
    )
    try:
        # the subscription reaches the server's publisher after a while: warm up until the
        # first status arrives, then watch one goal from start to end
        assert wait_until(
            lambda: client(server).run({"steps": 1, "period": 0.0}, timeout=5) and statuses, 5.0
        )
        outcome = client(server).run({"steps": 2, "period": 0.02}, timeout=5)
        ended = (outcome.goal_id, GoalStatus.SUCCEEDED)
        assert wait_until(lambda: any(ended in _entries(m) for m in list(statuses)), 2.0)
    finally:
        sub.close()


def _entries(message: StatusMessage) -> set[tuple[str, int]]:
    return {(e.goal_id, e.status) for e in message.status_list}


def test_server_killed_mid_goal_is_reported_within_a_second(server: Bus) -> None:
    c = client(server)
    goal = running_goal(c, 10_000)
    errors: list[BaseException] = []
    done = threading.Event()
    t_kill = 0.0

    def wait() -> None:
        try:
            goal.result(timeout=20)
        except BaseException as exc:  # collected for the assertion
            errors.append(exc)
        done.set()

    threading.Thread(target=wait, daemon=True).start()
    time.sleep(0.2)
    t_kill = time.monotonic()
    os.kill(server.server.pid, signal.SIGKILL)  # type: ignore[attr-defined]
    assert done.wait(5)
    elapsed = time.monotonic() - t_kill
    assert errors and isinstance(errors[0], ServerGoneError), errors
    assert elapsed < 1.0, elapsed


def test_cli_send_goal_with_feedback_json(server: Bus) -> None:
    out = run_cli(
        server, "action", "send-goal", KEY, '{"steps": 3, "period": 0.01}', "--feedback", "--json"
    )
    assert out.returncode == 0, out.stderr
    lines = [json.loads(line) for line in out.stdout.splitlines()]
    assert lines[0]["accepted"] is True
    assert [ln["feedback"]["remaining"] for ln in lines if "feedback" in ln] == [2, 1, 0]
    assert lines[-1]["status"] == 4 and lines[-1]["result"]["counted"] == 3
    out = run_cli(server, "action", "cancel", KEY)
    assert out.returncode == 0


def test_a_goal_arriving_after_its_deadline_is_refused(server: Bus) -> None:
    """A goal that queued in a frozen server reaches it after the client gave up: refused,
    nothing runs (the deadline is set by the client's acceptance timeout)."""
    send = ServiceClient[Any](server.session, KEY + "/_action/send_goal")
    gid = new_goal_id()
    late = {"goal_id": gid, "goal": {"steps": 5, "period": 0.01}, "deadline": time.time() - 1.0}
    reply = send.call(late)
    assert reply["accepted"] is False and reply["reason"].startswith("expired"), reply
    with pytest.raises(ServiceError) as unknown:  # never started
        ServiceClient[Any](server.session, KEY + "/_action/get_result").call({"goal_id": gid})
    assert unknown.value.code == "unknown_goal"
    # in time: accepted as usual
    ok = client(server).run({"steps": 1, "period": 0.0}, timeout=10)
    assert ok.status == GoalStatus.SUCCEEDED


def test_a_goal_whose_client_is_gone_is_cancelled(server: Bus) -> None:
    """The client's session closes mid-goal (as a killed or frozen client's lease ends): the
    server cancels the goal it was waiting for."""
    from objectgrabber.bus.session import open_client

    other = open_client([server.endpoint])
    try:
        goal = client_of(other).send_goal({"steps": 1000, "period": 0.01})
    finally:
        other.close()
    get = ServiceClient[Any](server.session, KEY + "/_action/get_result", timeout=10)
    started = time.monotonic()
    outcome = get.call({"goal_id": goal.goal_id})
    assert outcome["status"] == GoalStatus.CANCELED, outcome
    assert time.monotonic() - started < 5.0


def test_status_publishes_changes_and_answers_the_history(server: Bus) -> None:
    """Each status publication carries the goals that changed, not every goal kept; a query
    on ``status`` lists them all."""
    import msgspec

    published: list[list[str]] = []
    lock = threading.Lock()

    def on_sample(sample: Any) -> None:
        msg = msgspec.msgpack.decode(sample.payload.to_bytes())
        with lock:
            published.append([e["goal_id"] for e in msg["status_list"]])

    c = client(server)
    ids = [c.run({"steps": 1, "period": 0.0}, timeout=10).goal_id for _ in range(3)]
    sub = server.session.declare_subscriber(KEY + "/_action/status", on_sample)
    try:
        time.sleep(0.2)  # the subscription reaches the router
        last = c.run({"steps": 1, "period": 0.0}, timeout=10).goal_id
        assert wait_until(lambda: len(published) >= 3, 2.0)  # accepted, executing, succeeded
    finally:
        sub.undeclare()
    with lock:
        assert all(entry == [last] for entry in published), published
    history = ServiceClient[Any](server.session, KEY + "/_action/status").call({})
    kept = {e["goal_id"]: e["status"] for e in history["status_list"]}
    assert all(kept.get(g) == GoalStatus.SUCCEEDED for g in [*ids, last]), kept


def test_goals_run_at_once_on_kept_workers(bus: Bus) -> None:
    """A server that runs goals side by side gives each its own worker while they run (three
    goals block until all three have started), and later goals reuse the kept workers."""
    from objectgrabber.bus.action import ActionServer

    started: list[int] = []
    all_in = threading.Event()
    lock = threading.Lock()

    def execute(_handle: Any) -> CountdownResult:
        with lock:
            started.append(threading.get_ident())
            if len(started) >= 3:
                all_in.set()
        assert all_in.wait(10.0), "goals did not run at the same time"
        return CountdownResult(0, "done", 0)

    key = "grabber/t/side_by_side"
    server = ActionServer(
        bus.session,
        key,
        dict,
        execute,
        lambda message: CountdownResult(1, message, 0),
        one_at_a_time=False,
    )
    try:
        c: ActionClient[Any, CountdownResult] = ActionClient(bus.session, key, CountdownResult)
        goals = [c.send_goal({}) for _ in range(3)]
        outcomes = [g.result(timeout=15) for g in goals]
        assert [o.status for o in outcomes] == [GoalStatus.SUCCEEDED] * 3
        assert len(set(started)) == 3
        for _ in range(5):
            assert c.run({}, timeout=10).status == GoalStatus.SUCCEEDED
        # one more thread at most: a goal that came while all three were finishing their last
        assert len(set(started)) <= 4
    finally:
        server.close()


def test_work_after_the_result_runs_once_it_is_replied(bus: Bus) -> None:
    """``GoalHandle.after_result`` work (a log line) runs only once the goal's result is
    replied and its final status published: here it waits for that status, which could not
    come if it ran first; one that raises is logged and the server goes on serving."""
    from objectgrabber.bus.action import ActionServer

    key = "grabber/t/after_result"
    ended: set[str] = set()
    changed = threading.Condition()

    def on_status(message: StatusMessage) -> None:
        with changed:
            ended.update(g.goal_id for g in message.status_list if g.status == GoalStatus.SUCCEEDED)
            changed.notify_all()

    after: list[bool] = []

    def execute(handle: Any) -> CountdownResult:
        def later() -> None:
            with changed:
                after.append(changed.wait_for(lambda: handle.goal_id in ended, 10.0))

        handle.after_result(later)
        handle.after_result(lambda: 1 / 0)
        return CountdownResult(0, "done", 0)

    status = Subscriber(bus.session, keys.action_key(key, keys.STATUS), StatusMessage, on_status)
    server = ActionServer(
        bus.session, key, dict, execute, lambda message: CountdownResult(1, message, 0)
    )
    try:
        c: ActionClient[Any, CountdownResult] = ActionClient(bus.session, key, CountdownResult)
        for _ in range(2):
            assert c.run({}, timeout=5).status == GoalStatus.SUCCEEDED
            assert wait_until(lambda: len(after) > 0, 15.0)
            assert after == [True]
            after.clear()
    finally:
        server.close()
        status.close()

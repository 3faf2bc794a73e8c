"""What the coordinator examples share: connecting, printing progress and results."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

import zenoh

from objectgrabber.bus.errors import BusError
from objectgrabber.cli.task_commands import StageLines
from objectgrabber.sdk import ManipFailed, connect
from objectgrabber.sdk.coordinator import Coordinator
from schemas.codes import ManipReturn
from schemas.coordinator import CoordinatorResult


def parser(description: str | None) -> argparse.ArgumentParser:
    """The options every coordinator example takes: ``--fleet``, ``--connect``, ``--quiet``."""
    p = argparse.ArgumentParser(
        description=description, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--fleet", default="ur10", help="fleet name (default ur10)")
    p.add_argument("--connect", action="append", help="router endpoint")
    p.add_argument("--quiet", action="store_true", help="no per-stage progress lines")
    return p


def run_example(
    args: argparse.Namespace, body: Callable[[Coordinator, zenoh.Session], None]
) -> int:
    """Connect, run ``body`` with the fleet's coordinator, and turn failures into exit codes
    (1: the task failed or a call was refused, 3: no router)."""
    session = open_session(args)
    if session is None:
        return 3
    try:
        body(coordinator(session, args), session)
    except ManipFailed as failure:
        print(f"FAILED: {failure}", file=sys.stderr)
        return 1
    except BusError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    finally:
        session.close()
    return 0


def open_session(args: argparse.Namespace) -> zenoh.Session | None:
    """A session to the router, or None after printing why not."""
    try:
        return connect(args.connect)
    except BusError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return None


def coordinator(session: zenoh.Session, args: argparse.Namespace) -> Coordinator:
    """The fleet's coordinator client, printing progress unless ``--quiet``."""
    return Coordinator(session, args.fleet, feedback=None if args.quiet else StageLines())


def show(title: str, result: CoordinatorResult) -> None:
    """Print a result: its code's name, message and pose."""
    pose = result.object_pose
    where = ""
    if pose is not None:
        p = pose.pose.position
        where = f" at ({p.x:.4f}, {p.y:.4f}, {p.z:.4f})"
    print(f"{title}: {ManipReturn(result.manip_return_code).name}{where}: {result.message}")

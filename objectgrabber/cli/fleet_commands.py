"""CLI commands that run fleets: ``grabber up``, ``grabber down``, ``grabber logs``."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import msgspec

from compose.control import DEFAULT_WAIT, stop_fleet
from compose.errors import NotRunningError, OverrideError, SupervisorError
from compose.fleet import FleetError, FleetSpec, load_fleet
from compose.logs import LogLine, console_line, follow, log_files, read_merged
from compose.overrides import apply_overrides
from compose.process import spawn_detached
from compose.runfolder import (
    DETACHED_OUT,
    fleet_dir,
    latest_run,
    read_state,
    run_root,
    supervised_fleets,
)
from compose.supervisor import DEFAULT_GRACE, DEFAULT_LEASE, Supervisor
from objectgrabber.bus.session import ENDPOINT_ENV, default_endpoints
from objectgrabber.cli.common import EXIT_ERROR_REPLY, EXIT_NO_SERVICE, EXIT_USAGE, CliExit
from robots.world_file import WorldFileError, load_world
from schemas import keys


def _load(args: argparse.Namespace) -> tuple[FleetSpec, str]:
    try:
        spec = load_fleet(args.fleet)
        name = keys.check_name(args.name or spec.name)
        if getattr(args, "world", None):
            load_world(args.world)  # a clear error now rather than from every service
            spec = msgspec.structs.replace(spec, world=args.world)
        return apply_overrides(spec, args.set or []), name
    except (FleetError, WorldFileError, ValueError) as exc:
        raise CliExit(EXIT_USAGE, str(exc)) from exc


def _endpoints(args: argparse.Namespace, spec: FleetSpec) -> list[str]:
    """``--connect``, else ``$GRABBER_ZENOH_CONNECT``, else the fleet file's router endpoint."""
    if args.connect:
        return list(args.connect)
    if os.environ.get(ENDPOINT_ENV, "").strip():
        return default_endpoints()
    return [spec.router.endpoint]


def cmd_up(args: argparse.Namespace) -> int:
    """Start a fleet and supervise it until Ctrl-C / SIGTERM / ``grabber down``."""
    spec, name = _load(args)
    endpoints = _endpoints(args, spec)
    root = run_root(args.run_dir)
    if args.detach:
        return _detach(args, spec, name, endpoints, root)
    sup = Supervisor(
        spec,
        root,
        name=name,
        endpoints=endpoints,
        lease=args.lease,
        grace=args.grace,
        zygote=args.start == "zygote",
    )
    try:
        return sup.run()
    except OverrideError as exc:
        raise CliExit(EXIT_USAGE, str(exc)) from exc
    except SupervisorError as exc:
        raise CliExit(EXIT_ERROR_REPLY, str(exc)) from exc


def _detach(
    args: argparse.Namespace, spec: FleetSpec, name: str, endpoints: list[str], root: Path
) -> int:
    """Run the supervisor in the background; return once the fleet is ready (or failed)."""
    argv = [sys.executable, "-m", "objectgrabber.cli.main", "up", args.fleet, "--name", name]
    argv += ["--run-dir", str(root), "--lease", str(args.lease), "--grace", str(args.grace)]
    argv += ["--start", args.start]
    for ep in endpoints:
        argv += ["--connect", ep]
    for item in args.set or []:
        argv += ["--set", item]
    if args.world:
        argv += ["--world", args.world]
    out_path = fleet_dir(name, root) / DETACHED_OUT
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with out_path.open("wb") as out:
        proc = spawn_detached(argv, out.fileno())
    bound = sum(s.ready_timeout for s in spec.services.values()) + 30.0
    deadline = time.monotonic() + bound
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            tail = out_path.read_text(errors="replace").splitlines()[-15:]
            raise CliExit(
                EXIT_ERROR_REPLY,
                f"fleet {name} did not start ({out_path}):\n" + "\n".join(tail),
            )
        state = read_state(name, root)
        if state and state.get("pid") == proc.pid and state.get("status") == "ready":
            print(
                f"fleet {name} ready (supervisor pid {proc.pid}); "
                f"`grabber logs {name}`, `grabber down {name}`",
                flush=True,
            )
            return 0
        time.sleep(0.1)
    raise CliExit(
        EXIT_ERROR_REPLY,
        f"fleet {name} not ready after {bound:g} s; it keeps starting in the background "
        f"(supervisor pid {proc.pid}, output in {out_path})",
    )


def cmd_down(args: argparse.Namespace) -> int:
    """Stop fleets started by ``grabber up`` (from any shell), and everything they started."""
    root = run_root(args.run_dir)
    if args.all:
        names = supervised_fleets(root)
        if not names:
            print(f"no fleet is up (nothing in {root})")
            return 0
    elif args.fleet:
        names = [args.fleet]
    else:
        raise CliExit(EXIT_USAGE, "name a FLEET (or --all)")
    code = 0
    for name in names:
        try:
            print(stop_fleet(name, root, args.wait), flush=True)
        except NotRunningError as exc:
            if not args.all:
                raise CliExit(EXIT_NO_SERVICE, str(exc)) from exc
        except SupervisorError as exc:
            print(f"grabber: {exc}", file=sys.stderr)
            code = EXIT_ERROR_REPLY
    return code


def _print_line(args: argparse.Namespace, line: LogLine, width: int) -> None:
    when = line.when.astimezone()
    if args.json:
        record: dict[str, Any] = {"time": when.isoformat(), "name": line.name, "text": line.text}
        print(json.dumps(record), flush=True)
    else:
        print(console_line(when, line.name, line.text, width), flush=True)


def cmd_logs(args: argparse.Namespace) -> int:
    """Print (and with ``--follow`` keep printing) the logs of a fleet's latest run."""
    root = run_root(args.run_dir)
    if args.run:
        run = Path(args.run) if Path(args.run).is_dir() else root / args.fleet / args.run
        if not run.is_dir():
            raise CliExit(EXIT_USAGE, f"no run {args.run!r} of fleet {args.fleet} in {root}")
    else:
        latest = latest_run(args.fleet, root)
        if latest is None:
            raise CliExit(
                EXIT_NO_SERVICE, f"fleet {args.fleet!r} never ran here (no logs in {root})"
            )
        run = latest
    files = log_files(run)
    if args.service:
        if args.service not in files:
            raise CliExit(
                EXIT_USAGE,
                f"no log of {args.service!r} in {run}; logs: {', '.join(files) or 'none'}",
            )
        files = {args.service: files[args.service]}
    lines, offsets = read_merged(files, args.lines)
    width = max((len(n) for n in files), default=0)
    for line in lines:
        _print_line(args, line, width)
    if not args.follow:
        return 0
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        for line in follow(files, offsets, stop):
            _print_line(args, line, width)
    except KeyboardInterrupt:
        stop.set()
    return 0


def add_parsers(sub: Any, common: argparse.ArgumentParser) -> None:
    """Register ``up``, ``down`` and ``logs`` on the CLI's subparsers."""
    run_dir_help = "run folder root (default $GRABBER_RUN_DIR or ~/.local/state/objectgrabber/runs)"

    p = sub.add_parser(
        "up",
        parents=[common],
        help="start a fleet and supervise it (Ctrl-C or `grabber down` stops it)",
        description="Start FLEET's router (unless one answers), its services in dependency "
        "order, restart crashed ones, and stop everything on Ctrl-C / SIGTERM.",
    )
    p.add_argument("fleet", help="fleet name (compose/FLEET.toml) or path to a fleet file")
    p.add_argument("--name", help="run it under this fleet name (keys grabber/NAME/...)")
    p.add_argument(
        "--set",
        action="append",
        metavar="SERVICE.OPTION=VALUE",
        help="override a service argument for this run, e.g. executor.rate=max (repeatable)",
    )
    p.add_argument(
        "--world",
        help="world file for every service of the fleet: a name in robots/worlds (e.g. "
        "cafe_table_posts) or a path (default: the fleet file's `world`)",
    )
    p.add_argument(
        "--lease",
        type=float,
        default=DEFAULT_LEASE,
        help=f"Zenoh lease of the services [s]: a frozen service turns stale after it "
        f"(default {DEFAULT_LEASE:g}; 0: Zenoh's default, 10)",
    )
    p.add_argument(
        "--grace",
        type=float,
        default=DEFAULT_GRACE,
        help=f"stop grace per service [s]: SIGINT, SIGTERM at half, SIGKILL (default "
        f"{DEFAULT_GRACE:g})",
    )
    p.add_argument(
        "--start",
        choices=["zygote", "exec"],
        default="zygote",
        help="how services start: forked from a zygote that imported their modules once "
        "(default), or each as its own `python -m` (exec)",
    )
    p.add_argument("--detach", action="store_true", help="run in the background once ready")
    p.add_argument("--run-dir", help=run_dir_help)
    p.set_defaults(func=cmd_up)

    p = sub.add_parser("down", parents=[common], help="stop a fleet started by `grabber up`")
    p.add_argument("fleet", nargs="?", help="fleet name (as given to --name, if renamed)")
    p.add_argument("--all", action="store_true", help="stop every fleet that is up here")
    p.add_argument(
        "--wait",
        type=float,
        default=DEFAULT_WAIT,
        help=f"longest wait for the supervisor to stop [s] before killing (default "
        f"{DEFAULT_WAIT:g})",
    )
    p.add_argument("--run-dir", help=run_dir_help)
    p.set_defaults(func=cmd_down)

    p = sub.add_parser("logs", parents=[common], help="print the logs of a fleet's latest run")
    p.add_argument("fleet", help="fleet name (as given to --name, if renamed)")
    p.add_argument("service", nargs="?", help="only this service (or supervisor, router)")
    p.add_argument("-f", "--follow", action="store_true", help="keep printing new lines")
    p.add_argument("-n", "--lines", type=int, help="only the last N lines")
    p.add_argument("--run", help="an older run (its folder name or path) instead of the latest")
    p.add_argument("--run-dir", help=run_dir_help)
    p.set_defaults(func=cmd_logs)

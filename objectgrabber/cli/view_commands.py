"""CLI command ``grabber view FLEET``: a live 3D view of a fleet in the browser."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
from typing import Any

import msgspec

from objectgrabber.cli.common import EXIT_ERROR_REPLY, EXIT_USAGE, CliExit, session
from objectgrabber.fleet_status import started_with
from objectgrabber.viewer import DEFAULT_PORT
from schemas import keys


def cmd_view(args: argparse.Namespace) -> int:
    """Serve the 3D view of a fleet on 127.0.0.1 until interrupted."""
    # Imported here: the other commands need not load pinocchio, coal and meshcat.
    from objectgrabber.viewer.cloud import MIN_PERIOD, CloudSettings
    from objectgrabber.viewer.errors import ViewerBindError, ViewerError
    from objectgrabber.viewer.viewer import Viewer, load_fleet_spec
    from objectgrabber.viewer.world_model import load_world_spec

    logging.basicConfig(
        level=args.log_level.upper(), stream=sys.stderr, format="%(levelname)s %(message)s"
    )
    try:
        fleet = keys.check_name(args.fleet)
    except ValueError as exc:
        raise CliExit(EXIT_USAGE, str(exc)) from exc
    try:
        spec = load_fleet_spec(args.fleet_file or fleet)
    except ViewerError as exc:
        if args.fleet_file:
            raise CliExit(EXIT_USAGE, str(exc)) from exc
        # a renamed fleet (`grabber up ur10 --name cell2`): its supervisor knows its file
        try:
            with session(args) as s:
                running = started_with(s, fleet)
        except CliExit:  # no router to ask: say what was looked for
            running = None
        if running is None:
            hint = " (a renamed fleet: give its file with --fleet-file, or start it first)"
            raise CliExit(EXIT_USAGE, f"{exc}{hint}") from exc
        try:
            spec = load_fleet_spec(running[0])
        except ViewerError as again:
            raise CliExit(EXIT_USAGE, f"{running[0]}: {again}") from again
        if running[1] and not args.world:
            args.world = running[1]  # drawn as if given: the world it was started with
    if args.world:  # the world a fleet was started with (`grabber up F --world W`)
        try:
            load_world_spec(args.world)
        except ViewerError as exc:
            raise CliExit(EXIT_USAGE, str(exc)) from exc
        spec = msgspec.structs.replace(spec, world=args.world)
    cloud = None
    if args.cloud or args.cloud_every is not None:
        if args.cloud_every is not None and not args.cloud_every >= MIN_PERIOD:
            raise CliExit(EXIT_USAGE, f"--cloud-every takes at least {MIN_PERIOD:g} s")
        if not args.cloud_timeout > 0:
            raise CliExit(EXIT_USAGE, "--cloud-timeout takes a positive number of seconds")
        cloud = CloudSettings(every=args.cloud_every, timeout=args.cloud_timeout)
    with session(args) as s:
        try:
            viewer = Viewer(
                s,
                fleet,
                spec,
                port=args.port,
                update_rate=args.rate,
                poll_rate=args.poll_rate,
                cloud=cloud,
            )
        except ViewerError as exc:
            raise CliExit(EXIT_ERROR_REPLY, str(exc)) from exc
        previous = {
            sig: signal.signal(sig, lambda *_: viewer.request_stop())
            for sig in (signal.SIGINT, signal.SIGTERM)
        }
        try:
            url = viewer.start()
            if args.json:
                print(json.dumps({"fleet": fleet, "url": url}), flush=True)
            else:
                print(f"viewer of fleet {fleet}: {url}  (Ctrl-C to stop)", flush=True)
            viewer.wait()
        except ViewerBindError as exc:
            raise CliExit(EXIT_USAGE, str(exc)) from exc
        except ViewerError as exc:
            raise CliExit(EXIT_ERROR_REPLY, str(exc)) from exc
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            viewer.close()
    return 0


def add_parsers(sub: Any, common: argparse.ArgumentParser) -> None:
    """Register ``grabber view``."""
    p = sub.add_parser(
        "view",
        parents=[common],
        help="live 3D view of a fleet in the browser (127.0.0.1 only)",
        description="Serve a live 3D view of FLEET on http://127.0.0.1:PORT: the robot from "
        "its joint states, the table and objects from the simulator, the generic gripper "
        "frame, every model's frame and the current goal's key poses when published; with "
        "--cloud the depth camera's point cloud, refreshed on request.",
    )
    p.add_argument("fleet", help="fleet name (keys grabber/FLEET/)")
    p.add_argument(
        "--port",
        type=int,
        default=DEFAULT_PORT,
        help=f"port on 127.0.0.1 (default {DEFAULT_PORT}; 0 picks a free one)",
    )
    p.add_argument(
        "--fleet-file", help="fleet file naming robot and world (default compose/FLEET.toml)"
    )
    p.add_argument(
        "--world",
        help="world file to draw, as given to `grabber up FLEET --world` (default: the fleet "
        "file's `world`)",
    )
    p.add_argument(
        "--rate", type=float, default=30.0, help="redraws per second at most (default 30)"
    )
    p.add_argument(
        "--poll-rate",
        type=float,
        default=5.0,
        help="model-pose queries to the simulator per second (default 5)",
    )
    p.add_argument(
        "--cloud",
        action="store_true",
        help="draw the depth camera's point cloud (one camera/depth image, at most 60 000 "
        "points coloured by height) at start; the page's button or key c refreshes it",
    )
    p.add_argument(
        "--cloud-every",
        type=float,
        metavar="S",
        help="also refresh the point cloud every S seconds (implies --cloud; at least 0.5)",
    )
    p.add_argument(
        "--cloud-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="longest wait for a depth image [s] (default 10)",
    )
    p.add_argument("--log-level", default="WARNING", help="logging level (default WARNING)")
    p.set_defaults(func=cmd_view)

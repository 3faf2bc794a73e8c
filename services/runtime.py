"""A service process's ``main``: arguments, fleet file, session, :class:`Node`, ready, spin.

Every service module's ``main`` is :func:`run_node`: it parses ``--fleet``, ``--fleet-file`` and
``--connect``, reads the fleet file (the services this one depends on come from its ``depends``),
opens a client session, lets the service load and declare what it serves, waits (bounded by the
fleet file's ``ready_timeout``) for the services it depends on, declares the liveliness token
``grabber/<fleet>/<name>`` once it is ready, and closes cleanly on SIGINT/SIGTERM. The supervisor
starts every service at once, so each loads its libraries and models while the ones it depends
on load theirs.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
import threading
import time
from collections.abc import Callable, Sequence

import msgspec

from compose.fleet import FleetError, FleetSpec, load_fleet
from objectgrabber.bus.errors import BusError
from objectgrabber.bus.node import Node
from objectgrabber.bus.session import default_endpoints, open_client
from objectgrabber.bus.shutdown import install_stop_signals
from robots.spec import RobotSpecError

#: How long a busy Python thread keeps the GIL while another waits for it [s] (CPython's
#: default 5 ms). A service answers queries on Zenoh's threads while its own threads plan or
#: step the physics; at 5 ms every answer could wait several such slices (a trajectory's
#: acceptance took 5–14 ms). At 0.5 ms the example cycle's dead time drops 20–40 ms on the
#: UR10, and a pick-and-place at --rate max runs faster too (UR10 0.39 → 0.36 s, Baxter
#: 1.44 → 1.25 s of wall clock): the waiting costs more than the extra switches.
SWITCH_INTERVAL = 0.0005


def service_argparser(name: str, description: str = "") -> argparse.ArgumentParser:
    """The arguments every service takes: ``--fleet``, ``--fleet-file``, ``--connect``,
    ``--world``."""
    parser = argparse.ArgumentParser(prog=f"python -m services.{name}", description=description)
    parser.add_argument("--fleet", required=True, help="fleet name: keys live under grabber/FLEET/")
    parser.add_argument(
        "--fleet-file",
        help="fleet file (default: compose/FLEET.toml; a renamed fleet passes its file here)",
    )
    parser.add_argument(
        "--connect",
        action="append",
        help="router endpoint (repeatable; default $GRABBER_ZENOH_CONNECT or tcp/127.0.0.1:7447)",
    )
    parser.add_argument(
        "--world",
        help="world file name (robots/worlds/WORLD.toml) or path; default: the fleet file's "
        "`world` (the supervisor passes the same to every service)",
    )
    parser.add_argument("--log-level", default="INFO", help="logging level (default INFO)")
    return parser


def run_node(
    name: str,
    setup: Callable[[Node, FleetSpec, argparse.Namespace], None],
    *,
    description: str = "",
    add_arguments: Callable[[argparse.ArgumentParser], None] | None = None,
    argv: Sequence[str] | None = None,
    warm_up: Sequence[str | Callable[[], object]] = (),
    shared_memory: bool = False,
) -> int:
    """Run a service process: parse args, open the session, ``setup``, declare ready, spin.

    ``warm_up``: modules the service imports only at its first request (heavy ones, e.g.
    scipy's), or callables that build what it loads lazily: they are imported or called in a
    background thread once the service is ready, so neither the start-up nor, usually, the
    first request waits for them (a request that comes sooner waits on Python's import lock,
    or the callable's own lock, for the rest of it). ``shared_memory``: the session uses
    Zenoh's shared-memory transport (the depth images' path; off elsewhere, see
    :data:`objectgrabber.bus.session.SHARED_MEMORY`)."""
    parser = service_argparser(name, description)
    if add_arguments is not None:
        add_arguments(parser)
    args = parser.parse_args(argv)
    sys.setswitchinterval(SWITCH_INTERVAL)
    logging.basicConfig(
        level=args.log_level.upper(),
        stream=sys.stderr,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        fleet = load_fleet(args.fleet_file or args.fleet)
        if args.world:
            fleet = msgspec.structs.replace(fleet, world=args.world)
        session = open_client(args.connect or default_endpoints(), shared_memory=shared_memory)
    except (FleetError, RobotSpecError, BusError) as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        return 2
    service = fleet.services.get(name)
    node = Node(name, args.fleet, session, service.depends if service is not None else ())
    install_stop_signals(name, node.shutdown)
    try:
        setup(node, fleet, args)
        node.wait_for_dependencies(timeout=service.ready_timeout if service is not None else 60.0)
        node.ready()
        if warm_up:
            threading.Thread(
                target=_import_all, args=(name, warm_up), name="warm-up", daemon=True
            ).start()
        node.spin()
    except BusError as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        return 1
    finally:
        node.close()
    return 0


def _import_all(name: str, modules: Sequence[str | Callable[[], object]]) -> None:
    """Import ``modules`` (the service's deferred imports; a callable is called: a model to
    build once ready), logging how long it took."""
    started = time.perf_counter()
    for module in modules:
        if isinstance(module, str):
            importlib.import_module(module)
        else:
            module()
    took = time.perf_counter() - started
    names = ", ".join(m if isinstance(m, str) else getattr(m, "__name__", "?") for m in modules)
    logging.getLogger(name).debug("warmed up %s in %.2f s", names, took)

"""The router process a supervisor starts: ``python -m compose.router --listen EP [--peer P]...``.

Like ``grabber router``, plus ``--config JSON``: the fleet file's ``[router.config]`` (Zenoh
configuration paths → values, e.g. access control). Runs until SIGINT / SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
from collections.abc import Sequence

import zenoh

from objectgrabber.bus.session import default_endpoints, open_router
from objectgrabber.bus.shutdown import install_stop_signals


def main(argv: Sequence[str] | None = None) -> int:
    """Run the router until it is signalled."""
    parser = argparse.ArgumentParser(prog="python -m compose.router", description=__doc__)
    parser.add_argument("--listen", action="append", help="endpoint to listen on (repeatable)")
    parser.add_argument("--peer", action="append", help="another router to link to (repeatable)")
    parser.add_argument("--config", default="{}", help="extra Zenoh configuration (JSON object)")
    args = parser.parse_args(argv)
    listen = args.listen or default_endpoints()
    stop = threading.Event()
    install_stop_signals("router", stop.set)
    try:
        router = open_router(listen, args.peer or [], json.loads(args.config))
    except zenoh.ZError as exc:
        print(f"router: cannot listen on {', '.join(listen)}: {exc}", file=sys.stderr)
        return 1
    print(f"router {router.zid()} listening on {', '.join(listen)}", flush=True)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        router.close()
    print("router stopped", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

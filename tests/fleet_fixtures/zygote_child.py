"""A child for the zygote's tests: ``python -m fleet_fixtures.zygote_child --exit CODE`` prints
a line on stdout and one on stderr and exits with CODE; ``--hold`` instead starts a grandchild
in its own process group and waits for SIGINT / SIGTERM (then exits 0)."""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--exit", type=int, default=0)
    parser.add_argument("--hold", action="store_true")
    args = parser.parse_args()
    print(f"out {__name__} pid {os.getpid()} pgid {os.getpgid(0)} sid {os.getsid(0)}", flush=True)
    print(f"err {os.environ.get('ZYGOTE_TEST', '')}", file=sys.stderr, flush=True)
    if not args.hold:
        return args.exit
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    grandchild = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    print(f"grandchild {grandchild.pid}", flush=True)
    stop.wait(60.0)
    return 0


if __name__ == "__main__":
    sys.exit(main())

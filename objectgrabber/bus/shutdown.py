"""Stop signals for service processes: a clean stop on SIGTERM / SIGINT, bounded in time.

A service stops by closing its Zenoh session, which can block (a router that died at the same
moment, a callback still running). A process that outlives its supervisor is worse than one that
skips a clean close, so :func:`install_stop_signals` also arms a watchdog: the interpreter's
wake-up fd tells a daemon thread about the first signal even while the main thread is stuck in
native code, and the thread ends the process ``grace`` seconds later if it still runs, after
printing every thread's stack to stderr (the service's log) to show where it was stuck.
"""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
import threading
import time
from collections.abc import Callable

#: Seconds a process may take to stop after its first SIGTERM / SIGINT before it is ended.
DEFAULT_GRACE = 3.0

_STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)


def install_stop_signals(
    name: str, on_stop: Callable[[], None], grace: float = DEFAULT_GRACE
) -> None:
    """Call ``on_stop`` on SIGTERM / SIGINT; end the process with exit code 1 if it still runs
    ``grace`` [s] after the first of them. Call from the main thread."""
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)
    signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
    for sig in _STOP_SIGNALS:
        signal.signal(sig, lambda *_: on_stop())

    def watchdog() -> None:
        wanted = {int(s) for s in _STOP_SIGNALS}
        while True:
            data = os.read(read_fd, 64)
            if not data or wanted.intersection(data):
                break
        time.sleep(grace)
        try:
            print(
                f"{name}: still running {grace:g} s after the stop signal; ending the process",
                file=sys.stderr,
                flush=True,
            )
            faulthandler.dump_traceback(file=sys.stderr, all_threads=True)  # where it was stuck
        finally:  # a dead log reader (a SIGKILLed supervisor) makes these writes raise EPIPE
            os._exit(1)

    threading.Thread(target=watchdog, name=f"{name}-stop-watchdog", daemon=True).start()

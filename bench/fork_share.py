"""What a fork server would share between the services of the cells of one machine.

Every service today is its own ``python -m services.<name>``: each loads Python, NumPy, Zenoh,
msgspec, the schemas and its own modules into private memory. A fork server (one process that
imports all that once, then forks a child per service) would share those pages copy-on-write.
This measures it for real services against a real router: ``--copies`` cells' worth of each
service in ``--services``, started both ways, each child serving (its liveliness token up), then
the sum of their PSS (shared pages split between their users) and USS (pages only it has).

    python bench/fork_share.py [--services params frames manip_query] [--copies 4]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import psutil

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from compose.process import spawn, stop_group  # noqa: E402
from compose.testing import free_endpoint  # noqa: E402
from objectgrabber.bus.session import open_client  # noqa: E402

FLEET_FILE = str(ROOT / "compose" / "ur10.toml")

#: Run by ``python -c``: import every service module once, freeze the heap, then fork a child
#: per line ``fleet service`` read from stdin; print each child's PID.
ZYGOTE = r"""
import gc, importlib, os, sys
endpoint, names = sys.argv[1], sys.argv[2].split(",")
modules = {n: importlib.import_module(f"services.{n}.__main__") for n in names}
gc.freeze()  # what was imported stays out of the collector: fewer pages written after fork
print("ready", flush=True)
for line in sys.stdin:
    fleet, name = line.split()
    pid = os.fork()
    if pid == 0:
        os.dup2(os.open(os.devnull, os.O_RDWR), 0)
        os.dup2(0, 1)  # the zygote's stdout carries PIDs only
        sys.argv = [name, "--fleet", fleet, "--fleet-file", sys.argv[3], "--connect", endpoint]
        os._exit(modules[name].main())
    print(pid, flush=True)
"""


def memory(pids: list[int]) -> dict[str, float]:
    """Summed RSS, PSS and USS of ``pids`` [MB]."""
    infos = [psutil.Process(p).memory_full_info() for p in pids]
    return {k: sum(getattr(i, k) for i in infos) / 2**20 for k in ("rss", "pss", "uss")}


def wait_tokens(session: Any, keys: list[str], timeout: float = 120.0) -> None:
    """Wait (bounded) until every liveliness token in ``keys`` is up."""
    deadline = time.monotonic() + timeout
    missing = list(keys)
    while missing:
        if time.monotonic() > deadline:
            raise TimeoutError(f"not ready in {timeout:g} s: {missing}")
        missing = [
            k for k in missing if not any(r.ok for r in session.liveliness().get(k, timeout=1))
        ]
        time.sleep(0.1)


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--services", nargs="+", default=["params", "frames", "manip_query"])
    parser.add_argument("--copies", type=int, default=4, help="cells' worth of each service")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args()
    endpoint = free_endpoint()
    router = spawn([sys.executable, "-m", "compose.router", "--listen", endpoint])
    procs: list[Any] = [router]
    results: dict[str, Any] = {}
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                session = open_client([endpoint])
                break
            except Exception:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        jobs = [(f"x{k}", n) for k in range(args.copies) for n in args.services]
        started = time.monotonic()
        execd = []
        for fleet, name in jobs:
            argv = [sys.executable, "-m", f"services.{name}", "--fleet", fleet]
            execd.append(spawn([*argv, "--fleet-file", FLEET_FILE, "--connect", endpoint]))
        procs += execd
        wait_tokens(session, [f"grabber/{f}/{n}" for f, n in jobs])
        results["exec"] = {**memory([p.pid for p in execd]), "start_s": time.monotonic() - started}
        for p in execd:
            stop_group(p)
        started = time.monotonic()
        zygote = subprocess.Popen(
            [sys.executable, "-c", ZYGOTE, endpoint, ",".join(args.services), FLEET_FILE],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            process_group=0,  # its children too: stop_group ends them all
        )
        procs.append(zygote)
        assert zygote.stdin is not None and zygote.stdout is not None
        assert zygote.stdout.readline().strip() == "ready"
        imported = memory([zygote.pid])
        children = []
        for fleet, name in jobs:
            zygote.stdin.write(f"{fleet} {name}\n")
            zygote.stdin.flush()
            children.append(int(zygote.stdout.readline()))
        wait_tokens(session, [f"grabber/{f}/{n}" for f, n in jobs])
        results["fork"] = {
            **memory([zygote.pid, *children]),
            "start_s": time.monotonic() - started,
            "zygote": imported,
        }
        session.close()
    finally:
        for p in reversed(procs):
            stop_group(p)
    n = len(jobs)
    print(
        f"{n} services ({args.copies} cells' worth of {', '.join(args.services)}), each serving;"
        " summed memory [MB]"
    )
    print(f"{'started as':<34}{'RSS':>8}{'PSS':>8}{'USS':>8}{'start s':>9}")
    for how, label in (("exec", "python -m, one each (today)"), ("fork", "forked from one zygote")):
        r = results[how]
        print(f"{label:<34}{r['rss']:>8.0f}{r['pss']:>8.0f}{r['uss']:>8.0f}{r['start_s']:>9.1f}")
    z = results["fork"]["zygote"]
    saved = results["exec"]["pss"] - results["fork"]["pss"]
    print(
        f"the zygote alone after its imports: PSS {z['pss']:.0f} MB; saved: {saved:.0f} MB PSS, "
        f"{saved / n:.1f} MB a service"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

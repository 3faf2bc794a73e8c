"""Log lines of a fleet: written by the supervisor (file + console), read by ``grabber logs``.

A log file holds one line per output line of its process: ``<ISO 8601 local time> <text>``.
The console (the supervisor's stdout) shows ``HH:MM:SS.mmm <name> | <text>``.
"""

from __future__ import annotations

import collections
import heapq
import threading
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import TextIO

TAIL_LINES = 40


def now() -> datetime:
    """The current local time with its UTC offset."""
    return datetime.now().astimezone()


def console_line(when: datetime, name: str, text: str, width: int = 0) -> str:
    """``HH:MM:SS.mmm name | text``."""
    return f"{when.strftime('%H:%M:%S.%f')[:-3]} {name:<{width}} | {text}"


class Console:
    """The supervisor's stdout, shared by every log sink; stops writing if stdout goes away."""

    def __init__(self, stream: TextIO | None, width: int = 10) -> None:
        self._stream = stream
        self._lock = threading.Lock()
        self.width = width
        self.broken: OSError | None = None

    def emit(self, when: datetime, name: str, text: str) -> None:
        """Print one prefixed line (flushed)."""
        with self._lock:
            if self._stream is None:
                return
            try:
                self._stream.write(console_line(when, name, text, self.width) + "\n")
                self._stream.flush()
            except OSError as exc:  # stdout closed (e.g. a pipe reader left): keep the files
                self.broken = exc
                self._stream = None


class LogSink:
    """One process's log: a file (appended), the console and the last lines in memory."""

    def __init__(self, path: Path, name: str, console: Console) -> None:
        self.path = path
        self.name = name
        self._console = console
        self._lock = threading.Lock()
        self._tail: collections.deque[str] = collections.deque(maxlen=TAIL_LINES)
        self._file = path.open("a", encoding="utf-8")

    def write(self, text: str, echo: bool = True) -> None:
        """Record one line (thread-safe); ``echo`` also prints it on the console."""
        when = now()
        with self._lock:
            self._tail.append(text)
            if not self._file.closed:
                self._file.write(f"{when.isoformat(timespec='milliseconds')} {text}\n")
                self._file.flush()
        if echo:
            self._console.emit(when, self.name, text)

    def tail(self, n: int = 10) -> list[str]:
        """The last ``n`` lines written."""
        with self._lock:
            return list(self._tail)[-n:]

    def close(self) -> None:
        """Close the file."""
        with self._lock:
            self._file.close()


def pump(stream: Iterable[bytes], sink: LogSink) -> None:
    """Copy a child's output into ``sink`` line by line until EOF (run it in a thread)."""
    for raw in stream:
        sink.write(raw.decode("utf-8", "replace").rstrip("\r\n"))


@dataclass(frozen=True)
class LogLine:
    """One parsed line of a log file."""

    when: datetime
    seq: int
    name: str
    text: str


def parse_lines(name: str, lines: Iterable[str], start_seq: int = 0) -> Iterator[LogLine]:
    """Parse ``<ISO time> <text>`` lines; an unparsable line keeps the previous time."""
    last = datetime.fromtimestamp(0).astimezone()
    for seq, line in enumerate(lines, start_seq):
        stamp, _, text = line.rstrip("\n").partition(" ")
        try:
            last = datetime.fromisoformat(stamp)
        except ValueError:
            text = line.rstrip("\n")
        yield LogLine(last, seq, name, text)


def log_files(run: Path) -> dict[str, Path]:
    """``{name: path}`` of the ``*.log`` files of a run folder."""
    return {p.stem: p for p in sorted(run.glob("*.log"))}


def read_merged(
    files: dict[str, Path], lines: int | None = None
) -> tuple[list[LogLine], dict[str, int]]:
    """Every complete line of ``files`` in time order (the last ``lines`` only, if given), and
    the byte offsets read up to, for :func:`follow`."""
    per_file = []
    offsets: dict[str, int] = {}
    for name, path in files.items():
        data = path.read_bytes()
        complete = data[: data.rfind(b"\n") + 1]
        offsets[name] = len(complete)
        text = complete.decode("utf-8", "replace")
        per_file.append(list(parse_lines(name, text.splitlines())))
    merged = list(heapq.merge(*per_file, key=lambda ln: ln.when))
    return (merged[-lines:] if lines is not None and lines >= 0 else merged), offsets


def follow(
    files: dict[str, Path], offsets: dict[str, int], stop: threading.Event, poll: float = 0.2
) -> Iterator[LogLine]:
    """Yield lines appended to ``files`` after ``offsets`` until ``stop`` is set."""
    offsets = dict(offsets)
    while not stop.is_set():
        fresh: list[LogLine] = []
        for name, path in files.items():
            size = path.stat().st_size
            if size < offsets.get(name, 0):  # truncated: start over
                offsets[name] = 0
            if size == offsets.get(name, 0):
                continue
            with path.open("rb") as f:
                f.seek(offsets.get(name, 0))
                chunk = f.read()
            complete = chunk[: chunk.rfind(b"\n") + 1]
            offsets[name] = offsets.get(name, 0) + len(complete)
            if complete:
                text = complete.decode("utf-8", "replace")
                fresh.extend(parse_lines(name, text.splitlines()))
        yield from sorted(fresh, key=lambda ln: ln.when)
        if not fresh:
            stop.wait(poll)

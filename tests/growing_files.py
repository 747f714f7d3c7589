"""Waiting on a file that another process writes (a run's results CSV, its writer child)."""

from __future__ import annotations

import os
import time
from pathlib import Path


def wait_for_rows(path: Path, rows: int, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and path.read_bytes().count(b"\n") > rows:
            return
        time.sleep(0.05)
    raise AssertionError(f"{path} never reached {rows} rows")


def wait_until_stable(path: Path, quiet: float = 0.5, timeout: float = 30.0) -> None:
    """Wait until ``path`` stops growing (a writer child finishing its last rows)."""
    deadline = time.monotonic() + timeout
    last, since = -1, time.monotonic()
    while time.monotonic() < deadline:
        size = path.stat().st_size
        if size != last:
            last, since = size, time.monotonic()
        elif time.monotonic() - since > quiet:
            return
        time.sleep(0.05)


def _held_open(target: str) -> bool:
    """Whether any process has ``target`` open (Linux: its /proc/PID/fd links)."""
    for fds in Path("/proc").glob("[0-9]*/fd"):
        try:
            links = list(fds.iterdir())
        except OSError:  # gone, or not ours
            continue
        for link in links:
            try:
                if os.readlink(link) == target:
                    return True
            except OSError:
                continue
    return False


def wait_until_closed(path: Path, timeout: float = 30.0) -> None:
    """Wait until no process holds ``path`` open and it stopped growing (a writer's appender child,
    which keeps the file open until it has written its last frame, then exits): exact where
    :func:`wait_until_stable` waits out a fixed quiet time.  Twice in a row 50 ms apart, with the
    size unchanged, so that a child that has not run yet is not taken for one that has finished."""
    target = os.path.realpath(path)
    deadline = time.monotonic() + timeout
    last, quiet = -1, 0
    while time.monotonic() < deadline:
        size = path.stat().st_size
        quiet = quiet + 1 if size == last and not _held_open(target) else 0
        if quiet >= 2:
            return
        last = size
        time.sleep(0.05)
    raise AssertionError(f"{path} still open or growing after {timeout} s")

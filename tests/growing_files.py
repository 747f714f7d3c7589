"""Waiting on a file that another process writes (a run's results CSV, its writer child)."""

from __future__ import annotations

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

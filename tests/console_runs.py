"""A ``cosim run --console`` started the way a user starts it, for the console tests: the run's process
and the URL it prints once its console listens."""

from __future__ import annotations

import re
import subprocess
import sys
import time

from ssp_factory import ROOT

#: how long a run may take to print its console's URL: the first run of a fresh clone builds the FMUs
URL_TIMEOUT = 300.0


def start_console_run(arguments: list[str]) -> tuple[subprocess.Popen[str], str]:
    """``cosim run ARGUMENTS`` (which must include ``--console``) started from the repository; returns
    the process and the console's URL (with its token) as the run printed it."""
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "run", *arguments], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    deadline = time.monotonic() + URL_TIMEOUT
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line and proc.poll() is not None:
            raise AssertionError(f"the run ended before its console started: {proc.returncode}")
        found = re.search(r"console: (http://127\.0\.0\.1:\d+/\?token=\S+)", line)
        if found:
            return proc, found.group(1)
    proc.kill()
    raise AssertionError("no console URL printed")

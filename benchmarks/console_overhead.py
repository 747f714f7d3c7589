"""Does the live console slow a 1 kHz real-time loop?  Period error with and without it.

Runs the same system (default sbw_circle_rig, 1 ms steps) paced at real time through
``cosim.simulation.simulate`` twice: without the console, and with ``--console`` open and a client
attached (headless Chromium through Selenium when Debian's chromium-driver is installed, else a
server-sent-events reader in another process, which asks the server for the same work).  A timing
manipulator notes the wall clock at the start of every macro step; the period error is the wall
interval between two step starts minus the step.  Printed: median, p99 and max |period error|, the
pacer's overruns, the console's stream messages received.

    python benchmarks/console_overhead.py [--system sbw_circle_rig] [--seconds 8] [--client sse|blank]

The machine is shared (2 cores, other jobs): the numbers say what this machine gave at that moment;
``uptime``'s load average is printed with them.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from cosim.console import Console
from cosim.engine.changes import ChangePlan
from cosim.simulation import simulate

_READER = r"""
import sys, urllib.request
n = 0
with urllib.request.urlopen(sys.argv[1], timeout=30) as r:
    for line in r:
        if line.startswith(b"data: "):
            n += 1
print(n)
"""


class _StepClock:
    def __init__(self) -> None:
        self.walls: list[float] = []

    def step_commencing(self, t: float) -> None:
        self.walls.append(time.perf_counter())


class _TimedPlan(ChangePlan):
    def __init__(self, console: Console | None) -> None:
        super().__init__(None, console)
        self.clock = _StepClock()

    def start(self, *args: Any) -> list[Any]:
        return [self.clock, *super().start(*args)]


def attach_browser(url: str, client: str = "auto") -> tuple[Any, str]:
    """(handle, kind): headless Chromium via Selenium if present (``client`` auto or chromium), else (or
    with ``client`` sse) an SSE reader process."""
    driver_path = shutil.which("chromedriver")
    if client != "sse" and driver_path and shutil.which("chromium"):
        try:
            from selenium import webdriver
            from selenium.webdriver.chrome.service import Service

            options = webdriver.ChromeOptions()
            options.binary_location = shutil.which("chromium") or ""
            for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                         "--disable-background-networking", "--disable-component-update", "--disable-sync",
                         f"--user-data-dir={tempfile.mkdtemp(prefix='console_bench_')}"):
                options.add_argument(flag)
            browser = webdriver.Chrome(service=Service(driver_path), options=options)
            if client == "blank":  # the browser's own share: Chromium open on an empty page
                browser.get("about:blank")
                return browser, "headless chromium on about:blank (not the console's page)"
            browser.get(url)
            return browser, "headless chromium"
        except Exception as exc:  # noqa: BLE001 - fall back to the reader
            print(f"(chromium not usable: {type(exc).__name__}: {exc}; an SSE reader instead)")
    stream = url.replace("/?token=", "/api/stream?token=")
    return subprocess.Popen([sys.executable, "-c", _READER, stream], stdout=subprocess.PIPE, text=True), \
        "SSE reader process"


def measure(system: str, seconds: float, with_console: bool, client: str = "auto") -> list[str]:
    console = Console(window=5.0) if with_console else None
    plan = _TimedPlan(console)
    attached: list[Any] = []
    if console is not None:
        original = console.attach

        def attach(*args: Any) -> None:
            original(*args)
            attached.append(attach_browser(console.url, client))
        console.attach = attach  # type: ignore[method-assign]
    with tempfile.TemporaryDirectory(prefix="console_overhead_") as tmp:
        try:
            res = simulate(system, stop_time=seconds, real_time=1.0, output=Path(tmp) / "r.csv", changes=plan,
                           in_memory=False)
        finally:
            if console is not None:
                console.close()
    label = "with the console and " + attached[0][1] if attached else "without the console"
    received = ""
    if attached:
        handle, kind = attached[0]
        if kind.startswith("headless chromium on"):
            handle.quit()
        elif kind == "headless chromium":
            received = f", {handle.execute_script('return window.consoleReceived()')} stream messages drawn"
            handle.quit()
        else:
            out, _ = handle.communicate(timeout=30)
            received = f", {out.strip()} stream messages received"
    walls = np.asarray(plan.clock.walls[1:])  # the first interval includes the pacer's start
    error = np.abs(np.diff(walls) - 1e-3) * 1e6
    return [f"{label}: {len(error)} periods, |period error| median {np.median(error):.1f} us, "
            f"p99 {np.percentile(error, 99):.1f} us, max {error.max():.0f} us; overruns {res.stats.overruns}"
            f"{received}"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="sbw_circle_rig.ssp")
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--client", choices=("auto", "chromium", "sse", "blank"), default="auto",
                        help="what reads the console: headless Chromium (auto: when installed), an SSE "
                             "reader process (the server's work without a browser's rendering), or blank: "
                             "Chromium open on about:blank beside the console (the browser's own share)")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}, "
          f"{os.cpu_count()} cores; {args.system}, {args.seconds:g} s at 1 ms, real time")
    for with_console in (False, True):
        for line in measure(args.system, args.seconds, with_console, args.client):
            print(line)


if __name__ == "__main__":
    main()

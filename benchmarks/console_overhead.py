"""Does the live console slow a 1 kHz real-time loop?  Period error with and without it, and its CPU cost.

Runs the same system (default sbw_circle_rig, 1 ms steps) paced at real time through
``cosim.simulation.simulate``, alternately without the console and with ``--console`` open and a
client attached (headless Chromium through Selenium when Debian's chromium-driver is installed, else a
server-sent-events reader in another process, which asks the server for the same work):
without / with / without / with ... (``--repeats`` pairs), the loop in this process (the console's
server in its own, since it left the loop's; against ``main``'s package, in threads of this one).
A timing manipulator notes the wall clock at the start of every macro step; the period error is the
wall interval between two step starts minus the step, counted (as the pacer's overruns) after the
first ``--warmup`` seconds of each run (the page loads and fills its rolling window: its steady state).

Printed for each run: median, p99 and max |period error|, the pacer's overruns, the loop thread's
CPU; with the console also the CPU time per second of the console's server process and of the
client's processes (Chromium's browser, renderer, GPU and other processes), all from /proc/<pid>/stat
utime+stime, the stream messages the page took in and the frames it drew per second.  Then the
median of each kind's p99s and the verdict::

    p99 with / without = X.XX (limit 2.00); overruns added: N; met | not met

``overruns added``: the with-runs' overruns minus the without-runs' (summed).

    python benchmarks/console_overhead.py [--system sbw_circle_rig.ssp] [--seconds 4] [--warmup 5]
        [--repeats 8] [--client auto|chromium|sse|blank] [--pin] [--browser-nice N] [--rt-priority N]

The loop runs as ``cosim run --real-time`` runs it: its thread at SCHED_FIFO priority 80 from the first
paced step (``cosim.engine.loop_priority``; where permitted: root or CAP_SYS_NICE; the first run prints
what it got), both in the runs without and with the console, while the browser and the console's
server stay at normal priority.  ``--rt-priority 0`` measures the loop at normal priority (``cosim run
--real-time --rt-priority 0``), ``--rt-priority N`` at another priority.  ``--pin`` puts the loop's
process on core 0 and the browser and the console's server process on core 1
(``os.sched_setaffinity``, as a rig PC would be set up), ``--browser-nice N`` runs the browser below
the loop's priority; the default measurement does neither.  The
machine may be shared: the load average is printed before and after, and a figure taken at a load
above the core count says what the machine gave at that moment, not what the console costs on a
quiet one.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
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
_TICK = os.sysconf("SC_CLK_TCK")
LIMIT = 2.0  # the acceptance item: p99 with the console within 2x of without
WINDOW = 5.0  # the console's rolling window [s] (cosim run's default)


# -- CPU time from /proc -------------------------------------------------------------------------------
def _cpu_of(stat_path: str) -> float | None:
    """utime + stime [s] of a /proc/.../stat file (None: gone)."""
    try:
        with open(stat_path, "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / _TICK  # fields 14, 15 of stat(5), after "pid (comm)"


def descendants(root: int) -> list[int]:
    """``root`` and every process below it (a walk of /proc)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as f:
                ppid = int(f.read().rsplit(b")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(entry))
    found, todo = [], [root]
    while todo:
        pid = todo.pop()
        found.append(pid)
        todo.extend(children.get(pid, []))
    return found


def renice(pids: list[int], niceness: int) -> None:
    """Every thread of ``pids`` to ``niceness`` (Linux's nice is a thread's; new ones inherit it)."""
    for pid in pids:
        try:
            tids = os.listdir(f"/proc/{pid}/task")
        except OSError:
            continue
        for tid in tids:
            try:
                os.setpriority(os.PRIO_PROCESS, int(tid), niceness)
            except OSError:
                pass


def process_kind(pid: int) -> str:
    """browser, renderer, gpu, utility (network, storage), chromedriver, other (zygote, ...) or python (the
    SSE reader)."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            args = f.read().replace(b"\0", b" ").split()  # Chromium rewrites its title: one string
    except OSError:
        return "other"
    name = os.path.basename(args[0].decode(errors="replace")) if args else ""
    if "chromedriver" in name:
        return "chromedriver"
    types = [a.split(b"=", 1)[1].decode() for a in args if a.startswith(b"--type=")]
    if types:
        return {"renderer": "renderer", "gpu-process": "gpu", "utility": "utility"}.get(types[0], "other")
    return "browser" if "chrom" in name else "python" if "python" in name else "other"


class ClientCpu:
    """CPU seconds of a client's process tree, by kind of process, between two readings."""

    def __init__(self, root: int | None) -> None:
        self.root = root
        self.pids: dict[int, str] = {}
        self.start: dict[int, float] = {}

    def survey(self) -> None:
        """Find the tree's processes (a walk of /proc: before the timed part of the run)."""
        if self.root is not None:
            self.pids = {pid: process_kind(pid) for pid in descendants(self.root)}

    def read(self) -> dict[int, float]:
        return {pid: cpu for pid in self.pids if (cpu := _cpu_of(f"/proc/{pid}/stat")) is not None}

    def begin(self) -> None:
        self.start = self.read()

    def end(self) -> dict[str, float]:
        """CPU seconds by kind since :meth:`begin` (a process started since: all of its time)."""
        self.survey()
        used: dict[str, float] = {}
        for pid, cpu in self.read().items():
            kind = self.pids[pid]
            used[kind] = used.get(kind, 0.0) + cpu - self.start.get(pid, 0.0)
        return used


def steal() -> float:
    """CPU time [s] the hypervisor took from this (virtual) machine, all cores (/proc/stat's steal)."""
    try:
        with open("/proc/stat", "rb") as f:
            fields = f.readline().split()
        return int(fields[8]) / _TICK
    except (OSError, IndexError, ValueError):
        return 0.0


def own_cpu() -> tuple[float, float]:
    """(this process's CPU [s], its main thread's): the difference is the other threads' (the server)."""
    main = threading.main_thread().native_id
    return _cpu_of("/proc/self/stat") or 0.0, _cpu_of(f"/proc/self/task/{main}/stat") or 0.0


# -- the timed run -------------------------------------------------------------------------------------
class _StepClock:
    """A manipulator noting the wall clock at every macro step; CPU readings at the timed part's start."""

    def __init__(self, warmup: float, client: ClientCpu) -> None:
        self.warmup = warmup
        self.client = client
        self.server = ClientCpu(None)
        self.steal = 0.0
        self.walls: list[float] = []
        self.first_timed: int | None = None
        self.begun: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.pacer: Any = None
        self.overruns_before = 0  # the pacer's overruns during the warm-up

    def watch(self, pacer: Any, stats: Any) -> None:
        self.pacer = pacer

    def step_commencing(self, t: float) -> None:
        if self.first_timed is None and t >= self.warmup - 1e-9:
            self.client.begin()  # a few small /proc reads; this step's interval is left out
            self.server.begin()
            self.begun = (time.perf_counter(), *own_cpu())
            self.steal = steal()
            self.overruns_before = getattr(self.pacer, "overruns", 0)
            self.first_timed = len(self.walls) + 1
        self.walls.append(time.perf_counter())


class _TimedPlan(ChangePlan):
    def __init__(self, console: Console | None, clock: _StepClock) -> None:
        super().__init__(None, console)
        self.clock = clock

    def start(self, *args: Any) -> list[Any]:
        return [self.clock, *super().start(*args)]


@dataclass
class Run:
    label: str
    with_console: bool
    periods: int = 0
    median: float = 0.0
    p99: float = 0.0
    worst: float = 0.0
    overruns: int = 0
    loop_cpu: float = 0.0  # CPU s per s
    server_cpu: float = 0.0  # the console's server process
    others_cpu: float = 0.0  # this process's other threads
    client_cpu: dict[str, float] = field(default_factory=dict)
    received: int | None = None
    drawn: int | None = None
    plots: int | None = None  # plots on the page at the end (0: it drew nothing, the figure says nothing)
    seconds: float = 0.0
    page_seconds: float = 0.0  # since the client attached (the page's counters count from there)
    scheduling: str = ""  # what the run's real-time priority request got (RunStats.scheduling)
    steal: float = 0.0  # CPU s per s the hypervisor took from the machine (both cores)
    gaps: int = 0  # periods of 50 ms or more: a stopped machine (also counted as overruns)

    def line(self) -> str:
        text = (f"{self.label}: {self.periods} periods, |period error| median {self.median:.1f} us, "
                f"p99 {self.p99:.1f} us, max {self.worst:.0f} us; overruns {self.overruns}; "
                f"loop thread {1e3 * self.loop_cpu:.0f} ms CPU/s; {self.gaps} gaps of 50 ms or more, "
                f"the hypervisor's steal {1e3 * self.steal:.0f} ms/s")
        if self.with_console:
            text += (f"; server process {1e3 * self.server_cpu:.1f} ms CPU/s (the loop process's other "
                     f"threads {1e3 * self.others_cpu:.1f})")
            if self.client_cpu:
                total = sum(self.client_cpu.values())
                parts = ", ".join(f"{k} {1e3 * v:.0f}" for k, v in sorted(self.client_cpu.items()))
                text += f"; client {1e3 * total:.0f} ms CPU/s ({parts})"
            if self.received is not None:
                text += f"; {self.received / self.page_seconds:.1f} stream messages/s"
            if self.drawn is not None:
                text += f", {self.drawn / self.page_seconds:.1f} frames drawn/s"
            if self.plots is not None:
                text += f" of {self.plots} plots" if self.plots else " (NO PLOTS ON THE PAGE: no measurement)"
        return text


class Browser:
    """Headless Chromium through Selenium (None when not installed or not usable)."""

    FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--window-size=1400,1000")

    def __init__(self, driver: Any, profile: str) -> None:
        self.driver = driver
        self.profile = profile
        self.cpu = ClientCpu(driver.service.process.pid)

    @classmethod
    def launch(cls, core: int | None = None) -> Browser | None:
        driver_path, chromium = shutil.which("chromedriver"), shutil.which("chromium")
        if not (driver_path and chromium):
            return None
        try:
            from selenium import webdriver
            from selenium.webdriver.chrome.service import Service
        except ImportError:
            return None
        profile = tempfile.mkdtemp(prefix="console_bench_")
        options = webdriver.ChromeOptions()
        options.binary_location = chromium
        for flag in (*cls.FLAGS, f"--user-data-dir={profile}"):
            options.add_argument(flag)
        mine = os.sched_getaffinity(0)
        try:
            if core is not None:  # the driver and the browser inherit this thread's affinity
                os.sched_setaffinity(0, {core})
            return cls(webdriver.Chrome(service=Service(driver_path), options=options), profile)
        except Exception as exc:  # noqa: BLE001 - fall back to the reader
            print(f"(chromium not usable: {type(exc).__name__}: {exc}; an SSE reader instead)")
            shutil.rmtree(profile, ignore_errors=True)
            return None
        finally:
            os.sched_setaffinity(0, mine)

    def quit(self) -> None:
        self.driver.quit()
        shutil.rmtree(self.profile, ignore_errors=True)


def measure(system: str, seconds: float, warmup: float, with_console: bool, client: str,
            core: int | None, browser_nice: int = 0, rt_priority: int = 80) -> Run:
    console = Console(window=WINDOW) if with_console else None
    browser: Browser | None = None
    reader: subprocess.Popen[str] | None = None
    cpu = ClientCpu(None)
    label = "without the console"
    if console is not None and client != "sse":
        browser = Browser.launch(core)
        if browser is not None:
            cpu = browser.cpu
            if browser_nice:
                renice(descendants(browser.driver.service.process.pid), browser_nice)
            time.sleep(1.0)  # its start-up's tail, before the run
    if console is not None:
        shown = "on about:blank beside it" if client == "blank" else "showing it"
        label = f"with the console, headless chromium {shown}" if browser is not None \
            else "with the console, an SSE reader"
        original = console.attach

        def attach(*args: Any) -> None:
            nonlocal reader, cpu
            original(*args)
            server = getattr(getattr(console.server, "process", None), "pid", None)  # None: in-process
            if server is not None:
                if core is not None:  # the server's process beside the browser, off the loop's core
                    os.sched_setaffinity(server, {core})
                clock.server = ClientCpu(server)
                clock.server.survey()
            if browser is not None:
                browser.driver.get("about:blank" if client == "blank" else console.url)
                if browser_nice:  # the page's renderer, started since
                    renice(descendants(browser.driver.service.process.pid), browser_nice)
            else:
                stream = console.url.replace("/?token=", "/api/stream?token=")
                reader = subprocess.Popen([sys.executable, "-c", _READER, stream], stdout=subprocess.PIPE,
                                          text=True)
                cpu = ClientCpu(reader.pid)
            cpu.survey()
            clock.client = cpu
            attached.append(time.perf_counter())
        console.attach = attach  # type: ignore[method-assign]
    attached: list[float] = []
    clock = _StepClock(warmup, cpu)
    plan = _TimedPlan(console, clock)
    run = Run(label, console is not None)
    try:
        with tempfile.TemporaryDirectory(prefix="console_overhead_") as tmp:
            try:
                res = simulate(system, stop_time=warmup + seconds, real_time=1.0, output=Path(tmp) / "r.csv",
                               changes=plan, in_memory=False, rt_priority=rt_priority)
            finally:
                ended = (time.perf_counter(), *own_cpu())
                stolen = steal() - clock.steal
                used = clock.client.end()
                server_used = sum(clock.server.end().values())
                if browser is not None and client != "blank":
                    try:
                        run.received = int(browser.driver.execute_script("return window.consoleReceived()"))
                        run.drawn = int(browser.driver.execute_script(
                            "return window.consoleDrawn ? window.consoleDrawn() : null") or 0) or None
                        run.plots = int(browser.driver.execute_script(
                            "return document.querySelectorAll('.plot').length"))
                    except Exception:  # noqa: BLE001 - the page's counters are extras
                        pass
                if console is not None:
                    console.close()
    finally:
        if browser is not None:
            browser.quit()
    if reader is not None:
        out, _ = reader.communicate(timeout=30)
        run.received = int(out.strip() or 0)
    wall = ended[0] - clock.begun[0]
    run.seconds = wall
    run.page_seconds = ended[0] - attached[0] if attached else wall
    run.loop_cpu = (ended[2] - clock.begun[2]) / wall
    run.others_cpu = max(0.0, (ended[1] - ended[2]) - (clock.begun[1] - clock.begun[2])) / wall
    run.server_cpu = server_used / wall
    run.scheduling = res.stats.scheduling
    run.steal = stolen / wall
    run.client_cpu = {k: v / wall for k, v in used.items()}
    walls = np.asarray(clock.walls[clock.first_timed or 1:])  # the interval of the CPU readings left out
    error = np.abs(np.diff(walls) - 1e-3) * 1e6
    run.gaps = int(np.count_nonzero(error >= 50e3))
    run.periods, run.overruns = len(error), res.stats.overruns - clock.overruns_before
    run.median, run.p99, run.worst = np.median(error), np.percentile(error, 99), error.max()
    return run


def load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} ({os.cpu_count()} cores)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="sbw_circle_rig.ssp")
    parser.add_argument("--seconds", type=float, default=4.0, help="timed seconds of each run (default 4)")
    parser.add_argument("--warmup", type=float, default=WINDOW,
                        help="seconds at each run's start left out: the page loads and fills its rolling "
                             f"window (default {WINDOW:g}, the window)")
    parser.add_argument("--repeats", type=int, default=8,
                        help="pairs of runs, without then with (default 8: this machine's own stalls come in "
                             "bursts that 3 pairs do not average out)")
    parser.add_argument("--client", choices=("auto", "chromium", "sse", "blank"), default="auto",
                        help="what reads the console: headless Chromium (auto: when installed), an SSE "
                             "reader process (the server's work without a browser's rendering), or blank: "
                             "Chromium open on about:blank beside the console (the browser's own share)")
    parser.add_argument("--pin", action="store_true",
                        help="the loop's process on core 0, the browser on core 1 (as on a rig PC)")
    parser.add_argument("--rt-priority", type=int, default=80, metavar="N",
                        help="the loop's thread at SCHED_FIFO priority N from the first step of every run, "
                             "as cosim run --real-time does (default 80, cosim run's default); 0: normal "
                             "priority (cosim run --rt-priority 0); the browser and the console's server "
                             "stay at normal priority")
    parser.add_argument("--browser-nice", type=int, default=0, metavar="N",
                        help="run the browser's processes at nice N (default 0: the loop's priority, as a "
                             "browser the user starts; a rig PC would rather raise the loop's)")
    args = parser.parse_args()
    began = time.monotonic()
    core = None
    if args.pin:
        if len(os.sched_getaffinity(0)) < 2 or not {0, 1} <= os.sched_getaffinity(0):
            sys.exit("--pin needs cores 0 and 1")
        os.sched_setaffinity(0, {0})
        core = 1
    print(f"{load()}; {args.system}, {args.repeats} x (without, with), {args.seconds:g} s timed after "
          f"{args.warmup:g} s at 1 ms, real time; loop process nice {os.nice(0)}, "
          f"{'pinned to core 0, the browser to core 1' if args.pin else 'not pinned'}"
          + (f", the browser at nice {args.browser_nice}" if args.browser_nice else "")
          + (f", the loop's thread asks for SCHED_FIFO {args.rt_priority} (cosim run --real-time's default)"
             if args.rt_priority else ", the loop's thread at normal priority (--rt-priority 0)"),
          flush=True)
    runs: list[Run] = []
    for _ in range(args.repeats):
        for with_console in (False, True):
            run = measure(args.system, args.seconds, args.warmup, with_console, args.client, core,
                          args.browser_nice, args.rt_priority)
            runs.append(run)
            if args.rt_priority and len(runs) == 1:
                print(run.scheduling or "SCHED_FIFO: not asked (the run took no step)", flush=True)
            print(run.line(), flush=True)
    without = [r for r in runs if not r.with_console]
    with_ = [r for r in runs if r.with_console]
    p99_without = float(np.median([r.p99 for r in without]))
    p99_with = float(np.median([r.p99 for r in with_]))
    added = sum(r.overruns for r in with_) - sum(r.overruns for r in without)
    server = np.median([r.server_cpu for r in with_])
    kinds = sorted({k for r in with_ for k in r.client_cpu})
    client = {k: float(np.median([r.client_cpu.get(k, 0.0) for r in with_])) for k in kinds}
    print(f"median p99: without {p99_without:.1f} us ({', '.join(f'{r.p99:.0f}' for r in without)}), "
          f"with {p99_with:.1f} us ({', '.join(f'{r.p99:.0f}' for r in with_)}); overruns without "
          f"{[r.overruns for r in without]}, with {[r.overruns for r in with_]}")
    gaps = sum(r.gaps for r in with_) - sum(r.gaps for r in without)
    print(f"gaps of 50 ms or more (the machine stopped: the hypervisor's steal "
          f"{1e3 * float(np.median([r.steal for r in runs])):.0f} ms/s, median) without "
          f"{[r.gaps for r in without]}, with {[r.gaps for r in with_]}; overruns added besides them: "
          f"{sum(r.overruns for r in with_) - sum(r.overruns for r in without) - gaps}")
    print(f"the console's cost (median): server process {1e3 * server:.1f} ms CPU/s; client "
          f"{1e3 * sum(client.values()):.0f} ms CPU/s"
          + (f" ({', '.join(f'{k} {1e3 * v:.0f}' for k, v in client.items())})" if client else ""))
    loaded = os.getloadavg()[0] > (os.cpu_count() or 1)
    print(f"{load()} at the end, {time.monotonic() - began:.0f} s in all"
          + ("; the machine is loaded: these figures are not a quiet machine's" if loaded else ""))
    ratio = p99_with / p99_without if p99_without > 0 else float("inf")
    verdict = "met" if ratio <= LIMIT and added <= 0 else "not met"
    print(f"p99 with / without = {ratio:.2f} (limit {LIMIT:.2f}); overruns added: {added}; {verdict}")


if __name__ == "__main__":
    main()

"""The console's side of a run: an observer (the rolling buffer) and a manipulator (the page's requests).

Everything that touches a unit happens in the run loop's thread, between macro steps
(:meth:`Console.step_commencing`); the server's threads only read the buffer and the latest row, and
queue requests, each answered once the loop has applied (or refused) it.
"""

from __future__ import annotations

import base64
import math
import queue
import secrets
import sys
import threading
import time
from array import array
from collections import deque
from operator import itemgetter
from typing import Any

from ..engine.master import pattern_matches
from ..errors import CosimError

#: points per signal across the rolling window the loop keeps (every n-th sample: the rest is decimated)
WINDOW_POINTS = 500
#: default signals when --console-signals is not given: the first outputs of each unit, at most this many
DEFAULT_SIGNALS = 6
#: how long an HTTP request waits for the loop to apply a change [s]
APPLY_TIMEOUT = 5.0


class _Request:
    def __init__(self, kind: str, name: str = "", value: Any = None) -> None:
        self.kind, self.name, self.value = kind, name, value
        self.done = threading.Event()
        self.result: dict[str, Any] = {}
        #: taken by the loop, or given up by the server (a late request must not apply after its refusal)
        self.lock = threading.Lock()
        self.taken = self.cancelled = False


class Console:
    """Observer + manipulator of ``cosim run --console`` (see the package docstring)."""

    def __init__(self, signals: list[str] | None = None, port: int = 0, window: float = 5.0,
                 announce: bool = False, host: str = "127.0.0.1") -> None:
        self.patterns = list(signals or [])
        self.port = port
        self.host = host
        self.window = float(window)
        self.announce = announce
        self.token = secrets.token_urlsafe(18)
        self.server: Any = None
        self.state = "starting"  # starting | running | paused | stopping | finished | failed
        self._requests: queue.SimpleQueue[_Request] = queue.SimpleQueue()
        self._attention = False  # a request waits (read by the loop once per step)
        self._paused = False
        self._stop = False
        self._resume = threading.Event()
        #: set once the run's columns and signals are known (the observer's start) or the run has ended:
        #: the page's first request may come while the units still initialize
        self.ready = threading.Event()
        self.rows: deque[tuple[int, float, tuple[float, ...]]] = deque(maxlen=4 * WINDOW_POINTS)
        #: every stride-th sample goes into rows (set by attach from the window and the step)
        self.stride = 1
        self.latest: tuple[float, Any] | None = None
        self.seq = 0
        self.columns: list[str] = []
        self.signals: list[str] = []
        self.params: list[dict[str, Any]] = []
        self.faults: list[str] = []
        self.monitors: list[tuple[str, Any]] = []
        self.pacer: Any = None
        self.stats: Any = None
        self.changes: Any = None
        self.wall_start: float | None = None
        self.sim_start = 0.0
        self.stop_time = 0.0
        self.step = 1e-3
        self.title = ""
        self.error = ""
        #: seconds the page stays up after the run (--console-linger)
        self.linger = 0.0

    # -- set-up (ChangePlan.start, before initialization) ----------------------------------------------
    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/?token={self.token}"

    def attach(self, master: Any, units: dict[str, Any], changes: Any, start: float, stop: float) -> None:
        from .server import ConsoleServer

        self.changes = changes
        self.units = units
        self.step = master.step_size
        self.sim_start, self.stop_time = start, stop
        self.title = master.system.name
        self.stride = max(1, math.ceil(self.window / self.step / WINDOW_POINTS))
        self.rows = deque(maxlen=math.ceil(self.window / (self.stride * self.step)) + 2)
        self.params = []
        for inst, unit in units.items():
            for var in unit.variables.values():
                if var.causality == "parameter" and var.variability == "tunable":
                    lo, hi = changes.bounds.get((inst, var.name), (None, None))
                    self.params.append({"name": f"{inst}.{var.name}", "unit": var.unit or "1", "min": lo,
                                        "max": hi, "start": var.start, "description": var.description})
            session = getattr(unit, "session", None)
            monitor = getattr(session, "monitor", None)
            if monitor is not None and all(m is not monitor for _, m in self.monitors):
                self.monitors.append(("rig", monitor))
        self.server = ConsoleServer(self, self.host, self.port)
        self.port = self.server.port
        self.server.start()
        if self.announce:
            print(f"console: {self.url}", file=sys.stderr, flush=True)

    def watch(self, pacer: Any, stats: Any) -> None:
        """The run's pacer (overruns) and statistics, from the loop."""
        self.pacer, self.stats = pacer, stats

    # -- observer ------------------------------------------------------------------------------------
    def start(self, columns: list[str], units: dict[str, str | None], types: list[str] | None = None) -> None:
        self.columns = list(columns)
        self.units_of = dict(units)
        if self.patterns:
            chosen = [c for c in columns if any(pattern_matches(p, c) for p in self.patterns)]
            missing = [p for p in self.patterns if not any(pattern_matches(p, c) for c in columns)]
            if missing:
                from ..errors import InputError

                raise InputError(f"--console-signals {missing[0]!r} matches no recorded variable")
        else:  # round robin over the units: the first output of each, then the second, ...
            param_names = {p["name"] for p in self.params}
            by_unit: dict[str, list[str]] = {}
            for c in columns:
                if c not in param_names:
                    by_unit.setdefault(c.split(".", 1)[0], []).append(c)
            chosen = []
            for rank in range(max((len(v) for v in by_unit.values()), default=0)):
                chosen += [names[rank] for names in by_unit.values() if rank < len(names)]
            chosen = chosen[:DEFAULT_SIGNALS]
        self.signals = chosen
        index = [columns.index(c) for c in chosen]
        self._pick = itemgetter(*index) if len(index) > 1 else (lambda row, i=index[0]: (row[i],)) \
            if index else (lambda row: ())
        self.faults = [c for c in columns if "fault" in c.lower() or "safety" in c.lower()]
        self._param_index = {p["name"]: columns.index(p["name"]) for p in self.params if p["name"] in columns}
        self._fault_index = {c: columns.index(c) for c in self.faults}
        self._count = 0
        self.state = "running"
        self.ready.set()

    def sample(self, time_: float, values: Any, force: bool = False) -> None:
        self.latest = (time_, values)
        self._count += 1
        if self._count >= self.stride or force:
            self._count = 0
            self.seq += 1
            self.rows.append((self.seq, time_, self._pick(values)))
        if self.wall_start is None:
            self.wall_start = time.perf_counter()
            self.sim_start = time_

    def finish(self) -> None:
        if self.state not in ("failed",):
            self.state = "finished"
        self.ready.set()
        self._drain("the run has ended")

    def ended(self, failure: BaseException | None) -> None:
        """The run is over (``failure``: why it failed, shown on the page)."""
        if failure is not None:
            self.state = "failed"
            self.error = str(failure) or type(failure).__name__
        elif self.state != "failed":
            self.state = "finished"
        self.ready.set()
        self._drain("the run has ended")

    # -- manipulator -----------------------------------------------------------------------------------
    def step_commencing(self, t: float) -> str | None:
        if not self._attention:
            return None
        return self._serve(t)

    def _serve(self, t: float) -> str | None:
        resumed = False
        while True:
            self._handle_requests(t)
            if self._stop:
                self.state = "stopping"
                return "stop"
            if not self._paused:
                self._attention = not self._requests.empty()
                self.state = "running"
                return "resumed" if resumed else None
            self.state = "paused"
            resumed = True
            self._resume.wait(0.05)
            self._resume.clear()

    def _handle_requests(self, t: float) -> None:
        while True:
            try:
                request = self._requests.get_nowait()
            except queue.Empty:
                return
            with request.lock:
                if request.cancelled:
                    continue
                request.taken = True
            try:
                if request.kind == "set":
                    model, _, variable = request.name.partition(".")
                    entry = self.changes.apply(t, model, variable, "override", request.value, "console")
                    request.result = {"ok": True, "event": entry}
                elif request.kind == "pause":
                    self._paused = True
                    request.result = {"ok": True}
                elif request.kind == "resume":
                    self._paused = False
                    request.result = {"ok": True}
                elif request.kind == "stop":
                    self._stop = True
                    request.result = {"ok": True}
            except CosimError as exc:
                request.result = {"ok": False, "error": str(exc)}
            request.done.set()

    def _drain(self, why: str) -> None:
        while True:
            try:
                request = self._requests.get_nowait()
            except queue.Empty:
                return
            request.result = {"ok": False, "error": why}
            request.done.set()

    # -- for the server's threads ----------------------------------------------------------------------
    def submit(self, kind: str, name: str = "", value: Any = None) -> dict[str, Any]:
        """Queue a request for the loop and wait for its answer."""
        if self.state in ("finished", "failed", "stopping"):
            return {"ok": False, "error": "the run has ended"}
        if kind == "set":
            model, _, variable = name.partition(".")
            try:
                self.changes.check(model, variable, "override", value, f"console: {name}")
            except CosimError as exc:
                return {"ok": False, "error": str(exc)}
        request = _Request(kind, name, value)
        self._requests.put(request)
        self._attention = True
        self._resume.set()
        if not request.done.wait(APPLY_TIMEOUT):
            with request.lock:
                if not request.taken:
                    request.cancelled = True
                    return {"ok": False, "error": "the run did not take the request in time (not applied; "
                                                  "is it still initializing?)"}
            request.done.wait()
        return request.result

    def info(self) -> dict[str, Any]:
        units_of = getattr(self, "units_of", {})  # none yet: the run ended before its first step
        return {"title": self.title, "signals": self.signals,
                "units": {s: units_of.get(s) for s in self.signals}, "params": self.params,
                "faults": self.faults, "window": self.window, "start": self.sim_start, "stop": self.stop_time,
                "step": self.step, "points": self.rows.maxlen, "token_required": True}

    def snapshot(self, after: int) -> tuple[int, dict[str, Any]]:
        """New rows after sequence number ``after``, and the run's state."""
        # the new rows as one little-endian float64 array (time, then the signals): no float formatting.
        # list() copies the deque in one C call (the loop cannot append meanwhile); sequence numbers are
        # consecutive, so the new rows are its last ``seq - after``: Python work only for those
        rows = list(self.rows)
        last = rows[-1][0] if rows else after
        flat = array("d")
        for _, t, v in rows[len(rows) - min(max(last - after, 0), len(rows)):]:
            flat.append(t)
            flat.extend(v)
        if sys.byteorder != "little":
            flat.byteswap()
        latest = self.latest
        state: dict[str, Any] = {"state": self.state, "error": self.error, "time": None, "rtf": None,
                                 "overruns": getattr(self.pacer, "overruns", 0) if self.pacer else 0,
                                 "real_time": self.pacer is not None}
        params: dict[str, Any] = {}
        faults: dict[str, Any] = {}
        if latest is not None:
            t, values = latest
            state["time"] = t
            if self.wall_start is not None:
                wall = time.perf_counter() - self.wall_start
                state["rtf"] = (t - self.sim_start) / wall if wall > 0 else None
            params = {name: values[i] for name, i in self._param_index.items()}
            faults = {name: values[i] for name, i in self._fault_index.items()}
        safety = []
        for inst, monitor in self.monitors:
            fault = getattr(monitor, "fault", None)
            history = [{"cycle": r.cycle, "fault": getattr(r.fault, "name", str(r.fault)), "detail": r.detail}
                       for r in list(getattr(monitor, "history", []) or [])]
            safety.append({"unit": inst, "armed": bool(getattr(monitor, "armed", False)),
                           "fault": getattr(fault, "name", str(fault)), "latched": history})
        events = self.changes.entries() if self.changes is not None else []
        return last, {"rows": base64.b64encode(flat.tobytes()).decode(), "width": 1 + len(self.signals),
                      "state": state, "safety": safety, "faults": faults, "params": params,
                      "events": events[-50:], "events_total": len(events)}

    def close(self) -> None:
        if self.server is not None and self.linger > 0:
            print(f"console: the run has ended; the page stays up {self.linger:g} s (Ctrl-C to leave)",
                  file=sys.stderr, flush=True)
            try:
                time.sleep(self.linger)
            except KeyboardInterrupt:
                pass
        if self.server is not None:
            self.server.stop()
            self.server = None

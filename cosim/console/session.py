"""The console's side of a run: an observer (the sampled rows) and a manipulator (the page's requests).

Everything that touches a unit happens in the run loop's thread, between macro steps
(:meth:`Console.step_commencing`).  The server is another process (:mod:`.server`): the loop writes
every n-th row into a shared-memory ring (:mod:`.ring`: one ``struct.pack_into``, no lock), sends the
slowly-changing state (run state, safety state, changes) as small messages only when it changes, and
once per macro step compares a counter in the ring's header to see whether the page has posted a
request; a request is then read from a pipe, validated and applied here, and answered with the loop's
verdict.
"""

from __future__ import annotations

import math
import sys
import time
import weakref
from operator import itemgetter
from typing import Any

from ..engine.master import pattern_matches
from ..errors import CosimError
from .ring import REQUESTS, SIM_START, WALL_START, SampleRing
from .view import APPLY_TIMEOUT, ConsoleView

#: points per signal across the rolling window the loop keeps (every n-th sample: the rest is decimated)
WINDOW_POINTS = 500
#: default signals when --console-signals is not given: the first outputs of each unit, at most this many
DEFAULT_SIGNALS = 6
#: the ring's length without a run's window (a console fed by hand)
DEFAULT_POINTS = 4 * WINDOW_POINTS
_NUMERIC = ("Real", "Integer", "Enumeration", "Boolean")

__all__ = ["APPLY_TIMEOUT", "Console"]


class Console:
    """Observer + manipulator of ``cosim run --console`` (see the module docstring)."""

    def __init__(self, signals: list[str] | None = None, port: int = 0, window: float = 5.0,
                 announce: bool = False, host: str = "127.0.0.1") -> None:
        import secrets

        self.patterns = list(signals or [])
        self.port = port
        self.host = host
        self.window = float(window)
        self.announce = announce
        self.token = secrets.token_urlsafe(18)
        #: the handle on the server's process (:class:`~.server.ConsoleServer`), once connected
        self.server: Any = None
        self.state = "starting"  # starting | running | paused | stopping | finished | failed
        self.error = ""
        self._paused = False
        self._stop = False
        #: the sampled rows: a shared-memory ring (made by :meth:`start`), read by the server's process
        self.rows: SampleRing | None = None
        self.points = DEFAULT_POINTS
        #: every stride-th sample goes into rows (set by attach from the window and the step)
        self.stride = 1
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
        #: seconds the page stays up after the run (--console-linger)
        self.linger = 0.0
        #: what the server shows, kept here too from the same messages (:meth:`snapshot`, :meth:`info`)
        self.view = ConsoleView()
        self._count = 0
        self._requests_seen = -1.0  # the first step looks for requests whatever the counter says
        self._header: Any = None  # the ring's header (its REQUESTS counter)
        self._events_sent = 0
        self._safety_seen: Any = None

    # -- set-up (ChangePlan.start, before initialization) ----------------------------------------------
    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/?token={self.token}"

    @property
    def ready(self) -> Any:
        """Set once the run's signals are known or the run has ended (an :class:`threading.Event`)."""
        return self.view.ready

    def attach(self, master: Any, units: dict[str, Any], changes: Any, start: float, stop: float) -> None:
        from .server import ConsoleServer

        self.changes = changes
        self.units = units
        self.step = master.step_size
        self.sim_start, self.stop_time = start, stop
        self.title = master.system.name
        self.stride = max(1, math.ceil(self.window / self.step / WINDOW_POINTS))
        self.points = math.ceil(self.window / (self.stride * self.step)) + 2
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
        self.server.start()  # its start-up overlaps the units' initialization; start() waits for it
        if self.announce:
            print(f"console: {self.url}", file=sys.stderr, flush=True)

    def connect(self, server: Any) -> None:
        """``server`` (a :class:`~.server.ConsoleServer`) shows this console: it gets the run's set-up."""
        self.server = server
        self._safety_seen = self._safety_signature()
        server.send(self._config())

    def _config(self) -> tuple[str, dict[str, Any]]:
        return ("config", {"token": self.token, "title": self.title, "params": self.params,
                           "window": self.window, "start": self.sim_start, "stop": self.stop_time,
                           "step": self.step, "safety": self._safety()})

    def _publish(self, message: tuple[Any, ...]) -> None:
        """A change of the run's slow state: to this process's view and to the server's."""
        self.view.apply(message)
        if self.server is not None:
            self.server.send(message)

    def watch(self, pacer: Any, stats: Any) -> None:
        """The run's pacer (overruns) and statistics, from the loop."""
        self.pacer, self.stats = pacer, stats
        self._publish(("real_time", pacer is not None))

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
        kinds = dict(zip(columns, types, strict=False)) if types is not None else None

        def numeric(column: str) -> bool:  # a String column cannot go into the ring
            return kinds is None or kinds.get(column) in _NUMERIC

        self.faults = [c for c in columns if ("fault" in c.lower() or "safety" in c.lower()) and numeric(c)]
        shown_params = [p["name"] for p in self.params if p["name"] in columns and numeric(p["name"])]
        # a record: overruns, time, the signals, the parameters' values, the fault columns
        index = [columns.index(c) for c in (*chosen, *shown_params, *self.faults)]
        self._pick = itemgetter(*index) if len(index) > 1 else (lambda row, i=index[0]: (row[i],)) \
            if index else (lambda row: ())
        self.rows = SampleRing.create(2 + len(index), self.points + 1)
        weakref.finalize(self, self.rows.close)  # a console never closed (a test's): its memory freed
        self.view.ring = self.rows
        self._header = self.rows.fields
        if not self.view.config:  # no server: this process's view still needs the set-up
            self.view.apply(self._config())
        self._count = 0
        if self.server is not None:
            self.server.wait_up()  # before the first step: the server's start-up is not on the timed path
        self._publish(("start", {"signals": chosen, "units": {s: units.get(s) for s in chosen},
                                 "faults": self.faults, "params": shown_params, "ring": self.rows.name,
                                 "width": self.rows.width, "capacity": self.rows.capacity}))
        self._set_state("running")

    def sample(self, time_: float, values: Any, force: bool = False) -> None:
        self._count += 1
        if self._count >= self.stride or force:
            self._count = 0
            pacer = self.pacer
            overruns = pacer.overruns if pacer is not None else 0
            self.rows.write((overruns, time_, *self._pick(values)))  # type: ignore[union-attr]
            self._look_at_slow_state()
        if self.wall_start is None:
            self.wall_start = time.monotonic()
            self.sim_start = time_
            self.rows.set_header(SIM_START, time_)  # type: ignore[union-attr]
            self.rows.set_header(WALL_START, self.wall_start)  # type: ignore[union-attr]

    def _look_at_slow_state(self) -> None:
        """New changes, a new safety state: a message each (a few attribute reads when nothing is new)."""
        changes = self.changes
        if changes is not None and len(changes.log) != self._events_sent:
            entries = changes.entries()
            self._publish(("events", entries[self._events_sent:], len(entries)))
            self._events_sent = len(entries)
        if self.monitors:
            signature = self._safety_signature()
            if signature != self._safety_seen:
                self._safety_seen = signature
                self._publish(("safety", self._safety()))

    def _safety_signature(self) -> tuple[Any, ...]:
        return tuple((getattr(m, "armed", False), getattr(m, "fault", None),
                      len(getattr(m, "history", ()) or ())) for _, m in self.monitors)

    def _safety(self) -> list[dict[str, Any]]:
        safety = []
        for inst, monitor in self.monitors:
            fault = getattr(monitor, "fault", None)
            history = [{"cycle": r.cycle, "fault": getattr(r.fault, "name", str(r.fault)), "detail": r.detail}
                       for r in list(getattr(monitor, "history", []) or [])]
            safety.append({"unit": inst, "armed": bool(getattr(monitor, "armed", False)),
                           "fault": getattr(fault, "name", str(fault)), "latched": history})
        return safety

    def _set_state(self, state: str, error: str = "") -> None:
        if (state, error) != (self.state, self.error):
            self.state, self.error = state, error
            self._publish(("state", state, error))

    def finish(self) -> None:
        if self.rows is not None:
            self._look_at_slow_state()
        if self.state != "failed":
            self._set_state("finished")
        self._drain("the run has ended")

    def ended(self, failure: BaseException | None) -> None:
        """The run is over (``failure``: why it failed, shown on the page)."""
        if self.rows is not None:
            self._look_at_slow_state()
        if failure is not None:
            self._set_state("failed", str(failure) or type(failure).__name__)
        elif self.state != "failed":
            self._set_state("finished")
        self.view.ready.set()
        self._drain("the run has ended")

    # -- manipulator -----------------------------------------------------------------------------------
    def step_commencing(self, t: float) -> str | None:
        header = self._header
        if header is None or header[REQUESTS] == self._requests_seen:  # one load: no request waits
            return None
        return self._serve(t)

    def _serve(self, t: float) -> str | None:
        resumed = False
        while True:
            self._handle_requests(t)
            if self._stop:
                self._set_state("stopping")
                return "stop"
            if not self._paused:
                self._set_state("running")
                return "resumed" if resumed else None
            self._set_state("paused")
            resumed = True
            server = self.server
            if server is None or not server.alive:  # nobody can resume it
                self._paused = False
                continue
            server.poll(0.05)  # until a request comes (handled at the top of the loop)

    def _handle_requests(self, t: float) -> None:
        server = self.server
        if self.rows is not None:
            self._requests_seen = self.rows.header(REQUESTS)  # before the pipe: a later one is seen next step
        while server is not None and (request := server.next_request()) is not None:
            _, rid, kind, name, value, deadline = request
            result: dict[str, Any]
            try:
                if time.monotonic() > deadline:  # the page was told it was not applied
                    result = {"ok": False, "error": "the run did not take the request in time (not applied; "
                                                    "is it still initializing?)"}
                elif kind == "set":
                    model, _, variable = str(name).partition(".")
                    self.changes.check(model, variable, "override", value, f"console: {name}")
                    entry = self.changes.apply(t, model, variable, "override", value, "console")
                    result = {"ok": True, "event": entry}
                elif kind == "pause":
                    self._paused = True
                    result = {"ok": True}
                elif kind == "resume":
                    self._paused = False
                    result = {"ok": True}
                elif kind == "stop":
                    self._stop = True
                    result = {"ok": True}
                else:
                    result = {"ok": False, "error": f"unknown request {kind!r}"}
            except CosimError as exc:
                result = {"ok": False, "error": str(exc)}
            server.answer(rid, result)

    def _drain(self, why: str) -> None:
        server = self.server
        while server is not None and (request := server.next_request()) is not None:
            server.answer(request[1], {"ok": False, "error": why})

    # -- what the server shows (here: this process's view of it) ------------------------------------------
    def info(self) -> dict[str, Any]:
        return self.view.info()

    def snapshot(self, after: int) -> tuple[int, dict[str, Any]]:
        """New rows after sequence number ``after``, and the run's state, as the server sends them."""
        return self.view.snapshot(after)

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
        if self.rows is not None:
            self._header = None
            self.rows.close()

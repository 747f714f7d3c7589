"""What the console's server knows of a run: built from the loop's messages and its sample ring.

A :class:`ConsoleView` lives in the server's process (:mod:`.server`); the loop's :class:`~.Console`
keeps one too, fed by the same messages, for :meth:`Console.snapshot` in its own process.  The
messages (tuples, rare: each sent when what it says changes):

``("config", {...})``
    the run's title, token, time axis, tunable parameters (unit, bounds, start value), safety state;
``("real_time", bool)``, ``("state", state, error)``, ``("safety", [...])``
    whether the run is paced, its run state (starting, running, paused, stopping, finished, failed),
    the rig's safety monitors;
``("start", {...})``
    the plotted signals, their units, the fault columns, and the sample ring's name and layout;
``("events", [...], total)``
    the changes applied since the last such message (the events sidecar's entries);
``("answer", id, result)``
    the loop's verdict on a request of the page (:meth:`ConsoleView.submit`).

A record of the ring is ``overruns, time, signals..., parameters..., fault columns...``.
"""

from __future__ import annotations

import base64
import itertools
import sys
import threading
import time
from array import array
from typing import Any

from .ring import REQUESTS, SIM_START, WALL_START, SampleRing

#: how long a request of the page waits for the loop to take it [s]; the loop refuses it after that
APPLY_TIMEOUT = 5.0
#: and how long past that the server waits for the loop's verdict on one it took in time [s]
ANSWER_GRACE = 2.0
ENDED = ("finished", "failed", "stopping")
#: the page's events list: the last this many changes
EVENTS_SHOWN = 50


class _Waiting:
    def __init__(self) -> None:
        self.done = threading.Event()
        self.result: dict[str, Any] = {}


class ConsoleView:
    """The run as the server shows it (see the module docstring)."""

    def __init__(self) -> None:
        self.token = ""
        self.config: dict[str, Any] = {}
        self.params: list[dict[str, Any]] = []
        self.state = "starting"
        self.error = ""
        self.real_time = False
        self.safety: list[dict[str, Any]] = []
        self.events: list[dict[str, Any]] = []
        self.events_total = 0
        self.signals: list[str] = []
        self.units: dict[str, Any] = {}
        self.faults: list[str] = []
        self.ring: SampleRing | None = None
        self._params_named: list[str] = []
        self._rows = slice(16, 24)  # a slot's time and signals (set by the "start" message)
        self._param_at: list[tuple[int, str]] = []
        self._fault_at: list[tuple[int, str]] = []
        #: set once the run's signals are known (its units initialized) or the run has ended
        self.ready = threading.Event()
        #: where requests go (the pipe to the loop; None: this view takes none)
        self.link: Any = None
        self._lock = threading.Lock()
        self._waiting: dict[int, _Waiting] = {}
        self._ids = itertools.count(1)

    # -- the loop's messages ------------------------------------------------------------------------------
    def apply(self, message: tuple[Any, ...]) -> None:
        kind = message[0]
        if kind == "config":
            self.config = dict(message[1])
            self.token = self.config["token"]
            self.params = list(self.config["params"])
            self.safety = list(self.config.get("safety", []))
        elif kind == "real_time":
            self.real_time = bool(message[1])
        elif kind == "state":
            self._state(message[1], message[2])
        elif kind == "safety":
            self.safety = list(message[1])
        elif kind == "events":
            self.events = (self.events + list(message[1]))[-EVENTS_SHOWN:]
            self.events_total = int(message[2])
        elif kind == "start":
            self._start(message[1])
        elif kind == "answer":
            with self._lock:
                waiting = self._waiting.pop(int(message[1]), None)
            if waiting is not None:
                waiting.result = dict(message[2])
                waiting.done.set()

    def _start(self, layout: dict[str, Any]) -> None:
        self.signals = list(layout["signals"])
        self.units = dict(layout["units"])
        self.faults = list(layout["faults"])
        self._params_named = list(layout["params"])
        ring = self.ring
        if ring is None or ring.name != layout["ring"]:
            ring = SampleRing.attach(layout["ring"], layout["width"], layout["capacity"])
        n_signals, n_params = len(self.signals), len(self._params_named)
        self._rows = slice(8 * 2, 8 * (3 + n_signals))  # time and the signals: bytes of a slot
        self._param_at = list(enumerate(self._params_named, 2 + n_signals))
        self._fault_at = list(enumerate(self.faults, 2 + n_signals + n_params))
        with self._lock:
            self.ring = ring
            self._post()  # a request sent before the loop's first step: the loop looks now
        self.ready.set()

    def _state(self, state: str, error: str) -> None:
        with self._lock:
            self.state, self.error = state, error
            ended = state in ("finished", "failed")
            if ended:  # what the loop has not answered by now it never will (its answers come first)
                waiting, self._waiting = list(self._waiting.values()), {}
        if ended:
            self.ready.set()
            for w in waiting:
                w.result = {"ok": False, "error": "the run has ended"}
                w.done.set()

    # -- for the server's threads -------------------------------------------------------------------------
    def info(self) -> dict[str, Any]:
        c = self.config
        return {"title": c.get("title", ""), "signals": self.signals,
                "units": {s: self.units.get(s) for s in self.signals}, "params": self.params,
                "faults": self.faults, "window": c.get("window"), "start": c.get("start"),
                "stop": c.get("stop"), "step": c.get("step"),
                "points": self.ring.maxlen if self.ring is not None else None, "token_required": True}

    def snapshot(self, after: int) -> tuple[int, dict[str, Any]]:
        """New rows after sequence number ``after``, and the run's state."""
        ring = self.ring
        flat = array("d")
        last = after
        latest = None
        if ring is not None:
            first, last, slots = ring.read_after(after)
            if first <= last:
                size, rows = ring._slot_bytes, self._rows
                view = memoryview(slots)
                for i in range(last - first + 1):
                    flat.frombytes(view[i * size + rows.start:i * size + rows.stop])
                latest = ring.record(slots, last - first)
            else:
                latest = ring.latest()[1]
        if sys.byteorder != "little":
            flat.byteswap()
        state: dict[str, Any] = {"state": self.state, "error": self.error, "time": None, "rtf": None,
                                 "overruns": 0, "real_time": self.real_time}
        params: dict[str, Any] = {}
        faults: dict[str, Any] = {}
        if latest is not None and ring is not None:
            t = latest[1]
            state["time"] = t
            state["overruns"] = int(latest[0])
            wall_start = ring.header(WALL_START)
            if wall_start > 0:
                wall = time.monotonic() - wall_start
                state["rtf"] = (t - ring.header(SIM_START)) / wall if wall > 0 else None
            params = {name: latest[i] for i, name in self._param_at}
            faults = {name: latest[i] for i, name in self._fault_at}
        return last, {"rows": base64.b64encode(flat.tobytes()).decode(), "width": 1 + len(self.signals),
                      "state": state, "safety": self.safety, "faults": faults, "params": params,
                      "events": self.events, "events_total": self.events_total}

    def submit(self, kind: str, name: str = "", value: Any = None) -> dict[str, Any]:
        """Send a request of the page to the loop and wait for its verdict."""
        waiting = _Waiting()
        with self._lock:
            if self.state in ENDED:
                return {"ok": False, "error": "the run has ended"}
            if self.link is None:
                return {"ok": False, "error": "this console takes no requests"}
            rid = next(self._ids)
            self._waiting[rid] = waiting
            try:
                self.link.send_request(rid, kind, name, value, time.monotonic() + APPLY_TIMEOUT)
            except OSError:
                del self._waiting[rid]
                return {"ok": False, "error": "the run is gone"}
            self._post()
        if not waiting.done.wait(APPLY_TIMEOUT + ANSWER_GRACE):
            with self._lock:
                self._waiting.pop(rid, None)
            return {"ok": False, "error": "the run did not take the request in time (not applied; is it "
                                          "still initializing?)"}
        return waiting.result

    def _post(self) -> None:
        """Tell the loop a request waits (the ring's REQUESTS counter; with the lock held)."""
        ring = self.ring
        if ring is not None and self.link is not None:
            ring.set_header(REQUESTS, ring.header(REQUESTS) + 1)

    def close(self) -> None:
        if self.ring is not None:
            self.ring.close()
            self.ring = None

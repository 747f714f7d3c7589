"""Wall-clock limits for a run, and a bounded end after SIGTERM/SIGINT.

A unit that hangs inside ``fmi2DoStep`` never returns to the master loop, so
neither a limit checked between steps nor a Python signal handler (which only
runs when the main thread gets back to Python) can end the run.  The
:class:`Watchdog` is a thread that looks every 50 ms at

* the run's wall time (``max_wall_time``) and the current step's wall time
  (``max_step_wall_time``),
* the signals received: :func:`signal.set_wakeup_fd` has the C-level handler
  write every signal's number to a socket the thread reads, even while the
  main thread is stuck in foreign code.

On a limit it sets :attr:`expired` (the loop stops at the next step boundary
with a :class:`~cosim.errors.SimulationError`) and, where the unit runs
Python code (every Python FMU shares this interpreter), raises
:class:`WallClockExceeded` in the main thread, once and only while a step
runs (raised in the run's set-up or at its end, it escaped the run's error
handling).  If the run has still not
ended ``grace`` seconds after a limit or a signal, and ``hard`` is set (the
``cosim`` command line), it calls ``on_hard_stop``: the CSV writer flushes its
whole rows, temporary folders are removed, one line goes to stderr, and the
process exits (1 for a limit; for a signal 130 after SIGINT, 143 after SIGTERM, SIGHUP or SIGQUIT).
"""

from __future__ import annotations

import ctypes
import os
import select
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable

#: seconds between the watchdog's looks, and the default grace after SIGTERM / a limit
POLL = 0.05
GRACE = 3.0


class WallClockExceeded(Exception):  # noqa: N818 - the name says what happened
    """Raised in the main thread when a wall-clock limit is exceeded."""


class Watchdog:
    """See the module docstring; ``with Watchdog(...) as dog:`` around the run's steps."""

    def __init__(self, max_wall_time: float | None = None, max_step_wall_time: float | None = None,
                 grace: float = GRACE, hard: bool = False,
                 on_hard_stop: Callable[[str, int], None] | None = None) -> None:
        self.max_wall_time = max_wall_time
        self.max_step_wall_time = max_step_wall_time
        self.grace = grace
        self.hard = hard and on_hard_stop is not None
        self.on_hard_stop = on_hard_stop
        self.expired: str | None = None
        self._expired_at: float | None = None
        self._signal_at: float | None = None
        self._signal: int | None = None
        self._step_started: float | None = None
        self._step_time = 0.0
        self._run_started = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._main: int | None = None  # the thread running the steps
        self._interrupted = False  # WallClockExceeded raised in it
        self._socks: tuple[socket.socket, socket.socket] | None = None
        #: (read, write) ends the run's end writes to, so the thread's select() returns at once
        self._wake: tuple[socket.socket, socket.socket] | None = None
        self._old_wakeup: int | None = None

    # -- the run tells the watchdog where it is --------------------------------------
    def step_started(self, t: float) -> None:
        self._step_time = t
        self._step_started = time.monotonic()

    def step_done(self) -> None:
        self._step_started = None

    @property
    def needed(self) -> bool:
        return bool(self.max_wall_time or self.max_step_wall_time or self.hard)

    # -- life cycle -------------------------------------------------------------------
    def __enter__(self) -> Watchdog:
        self._run_started = time.monotonic()
        self._main = threading.get_ident()
        if not self.needed:
            return self
        if self.hard and threading.current_thread() is threading.main_thread():
            try:
                r, w = socket.socketpair()
                r.setblocking(False)
                w.setblocking(False)
                wake = socket.socketpair()
                self._old_wakeup = signal.set_wakeup_fd(w.fileno(), warn_on_full_buffer=False)
                self._socks, self._wake = (r, w), wake
            except (ValueError, OSError):
                self._socks = self._wake = None
        self._thread = threading.Thread(target=self._watch, name="cosim-watchdog", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._wake is not None:
            try:  # end the thread's select() now, not at its next POLL (up to 50 ms of every run)
                self._wake[1].send(b"\0")
            except OSError:
                pass
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self.expired is not None and self._main is not None:  # drop an exception not yet raised
            ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(self._main), None)
        if self._socks is not None:
            try:
                signal.set_wakeup_fd(self._old_wakeup if self._old_wakeup is not None else -1)
            except (ValueError, OSError):
                pass
            for s in self._socks + (self._wake or ()):
                s.close()
            self._socks = self._wake = None

    # -- the thread ---------------------------------------------------------------------
    def _expire(self, reason: str, now: float) -> None:
        if self.expired is None:
            self.expired = reason
            self._expired_at = now

    def _interrupt_the_step(self) -> None:
        """Raise :class:`WallClockExceeded` in the main thread, once, while a step is running: it
        lands in Python code the unit runs (a Python FMU).  Between steps the loop sees
        :attr:`expired` itself, and an exception raised there (in the run's set-up, say, with a
        limit of 1e-320 s) would escape the run's error handling."""
        if self._interrupted or self._step_started is None or self._main is None:
            return
        self._interrupted = True
        ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(self._main),
                                                   ctypes.py_object(WallClockExceeded))

    def _watch(self) -> None:
        while not self._stop.is_set():
            if self._socks is not None:
                waiting = [self._socks[0]] + ([self._wake[0]] if self._wake is not None else [])
                ready, _, _ = select.select(waiting, [], [], POLL)
                if self._socks[0] in ready:
                    try:
                        data = self._socks[0].recv(64)
                    except OSError:
                        data = b""
                    if data and self._signal_at is None:
                        self._signal = data[0]
                        self._signal_at = time.monotonic()
            else:
                self._stop.wait(POLL)
            now = time.monotonic()
            if self.max_wall_time and now - self._run_started > self.max_wall_time:
                self._expire(f"the run exceeded its wall-clock limit of {self.max_wall_time:g} s", now)
            started = self._step_started
            if self.max_step_wall_time and started is not None and now - started > self.max_step_wall_time:
                self._expire(f"the step at t={self._step_time:.9g} exceeded the per-step wall-clock limit "
                             f"of {self.max_step_wall_time:g} s", now)
            if self.expired is not None:
                self._interrupt_the_step()
            if not self.hard or self._stop.is_set():
                continue
            if self._signal_at is not None and now - self._signal_at > self.grace:
                name = signal.Signals(self._signal).name if self._signal else "signal"
                # 143 (128 + SIGTERM) for the signals that end a run as SIGTERM does, 130 for Ctrl-C
                code = 143 if name in ("SIGTERM", "SIGHUP", "SIGQUIT") else 130
                self._hard_stop(f"interrupted ({name}); the run did not stop within {self.grace:g} s", code)
            if self._expired_at is not None and now - self._expired_at > self.grace:
                self._hard_stop(f"{self.expired}; the unit did not return within {self.grace:g} s", 1)

    def _hard_stop(self, reason: str, code: int) -> None:
        assert self.on_hard_stop is not None
        try:
            self.on_hard_stop(reason, code)
        finally:
            sys.stderr.flush()
            os._exit(code)

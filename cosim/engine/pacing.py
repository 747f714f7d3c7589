"""Wall-clock pacing for ``--real-time [FACTOR]`` and hardware units.

:class:`Pacer` holds every macro step to an *absolute* deadline
``wall_start + (t - t_start) / factor``: no drift accumulates from sleep
jitter.  When the run falls behind by more than ``max_lag`` it does not rush
through the backlog (no catch-up burst, which would hammer a rig with
commands): the schedule is re-anchored at the present and the miss counted.
Waiting sleeps until ``spin`` seconds before the deadline and then spins, for
sub-millisecond accuracy without burning a core for the whole step.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def frozen_heap() -> Iterator[None]:
    """The heap as it is when the paced loop starts moved out of the collector's reach
    (``gc.collect(); gc.freeze()``), given back at the end (``gc.unfreeze()``).

    A full collection traverses every tracked object: with numpy, scipy and the units loaded that
    takes milliseconds, a whole 1 kHz period, at a moment the loop cannot choose.  Frozen, the
    collections left (of what the run itself allocates) take microseconds.  The collector stays on,
    so a run that makes reference cycles does not grow without bound (the rig adapter, with its
    bounded loop, turns it off instead: ``disable_gc`` in ``hil/configs``).
    """
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


class Pacer:
    def __init__(self, factor: float = 1.0, max_lag: float | None = None, spin: float = 2e-4) -> None:
        if not factor > 0:
            raise ValueError("real-time factor must be positive")
        self.factor = float(factor)
        self.max_lag = max_lag
        self.spin = spin
        self.overruns = 0
        self.max_late = 0.0
        self._wall0 = 0.0
        self._sim0 = 0.0

    def start(self, sim_time: float) -> None:
        self._wall0 = time.perf_counter()
        self._sim0 = sim_time

    def wait_until(self, sim_time: float, step_size: float) -> None:
        """Block until the wall clock reaches the deadline of ``sim_time``."""
        deadline = self._wall0 + (sim_time - self._sim0) / self.factor
        now = time.perf_counter()
        late = now - deadline
        if late > 0:
            max_lag = self.max_lag if self.max_lag is not None else step_size / self.factor
            self.max_late = max(self.max_late, late)
            if late > max_lag:
                self.overruns += 1
                # re-anchor: the next deadline is one step from now, not in the past
                self._wall0 = now - (sim_time - self._sim0) / self.factor
            return
        remaining = deadline - now
        if remaining > self.spin:
            time.sleep(remaining - self.spin)
        while time.perf_counter() < deadline:
            pass

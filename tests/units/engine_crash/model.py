"""A unit that fails its step at ``fail_at`` in one of the ways a unit can take its process down
(engine tests of out-of-process units, ``cosim run --isolate``)."""

from __future__ import annotations

import ctypes
import os
import time
from typing import Any

#: ``mode`` -> what the step does at ``fail_at``
MODES = {
    0: "nothing (the unit runs normally)",
    1: "abort() (SIGABRT)",
    2: "read address 0 (SIGSEGV)",
    3: "os._exit(3)",
    4: "raise SystemExit(0)",
    5: "raise a BaseException subclass of its own",
    6: "allocate memory without bound",
    7: "block for an hour",
}


class UnitGaveUp(BaseException):  # noqa: N818 - the name says what the unit does
    """Neither an Exception nor SystemExit/KeyboardInterrupt: what a careless ``except Exception`` misses."""


class Crash:
    """Clock output ``y = t``; from ``fail_at`` on, the step fails as :data:`MODES` ``[mode]`` says."""

    def __init__(self, fail_at: float, mode: int) -> None:
        if mode not in MODES:
            raise ValueError(f"mode = {mode!r}: one of {sorted(MODES)}")
        self.fail_at = fail_at
        self.mode = mode
        self.t = 0.0
        self._hoard: list[bytearray] = []

    def outputs(self, t: float, inputs: dict[str, Any]) -> dict[str, Any]:
        return {"y": self.t}

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        if self.mode and self.fail_at >= 0.0 and t >= self.fail_at - 1e-12:
            self._fail()
        self.t = t + dt

    def _fail(self) -> None:
        if self.mode == 1:
            os.abort()
        elif self.mode == 2:
            ctypes.string_at(0)
        elif self.mode == 3:
            os._exit(3)
        elif self.mode == 4:
            raise SystemExit(0)
        elif self.mode == 5:
            raise UnitGaveUp("the unit gave up")
        elif self.mode == 6:
            while True:
                self._hoard.append(bytearray(64 * 1024 * 1024))
        elif self.mode == 7:
            time.sleep(3600.0)

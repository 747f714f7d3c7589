"""FMU shell of the engine-test crash: its step fails from ``fail_at`` on, as ``mode`` says."""

from __future__ import annotations

from typing import Any

from ..shell import ShellSlave, Var
from .model import Crash


class engine_crash(ShellSlave):
    description = ("Clock output y = t whose step fails from fail_at >= 0 on: abort, segfault, _exit, "
                   "SystemExit, a BaseException, runaway memory or a hang (engine tests of --isolate)")
    DEFAULT_EXPERIMENT = (0.0, 1.0, 0.01)
    VARIABLES = (
        Var("fail_at", "parameter", "s", "time the step fails (negative: never)", start=-1.0),
        Var("mode", "parameter", "1", "how it fails: 0 not, 1 abort, 2 segfault, 3 _exit(3), "
            "4 SystemExit, 5 BaseException, 6 runaway memory, 7 hang", start=0, type="Integer"),
        Var("y", "output", "s", "time", depends_on=()),
    )

    def make_model(self, params: dict[str, Any]) -> Crash:
        return Crash(params["fail_at"], params["mode"])
